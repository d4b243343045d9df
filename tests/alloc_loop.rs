//! One closed-loop tick must not allocate, for every control law: the real
//! loop bodies, [`PlantLoop::step`] and [`ControllerLoop::step`] — core
//! tick, IPC publish and receive on both sides, the peer monitors' atomics,
//! the stop request and termination checks, the per-tick instruments
//! (latency histograms and the telemetry push to the recorder's forwarder
//! thread, and for the adaptive law the parameter estimate's push) — in realtime (poll) and lockstep (wait for the answer) mode.
//! Both ends run in this thread over real iceoryx2 services (a counting
//! allocator sees every allocation of the thread; the forwarder and
//! monitor threads are not real-time and may allocate).

mod common;
#[path = "common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::allocations_in;
use torqueloop::config::{ClockMode, Experiment, Overrides};
use torqueloop::ipc::telemetry::TelemetrySubscriber;
use torqueloop::ipc::{Endpoint, WaitOutcome};
use torqueloop::process::ControllerCore;
use torqueloop::process::loops::{
    CommandWait, ControllerLoop, Flow, LoopOptions, Offer, PlantLoop,
};
use torqueloop::rt::{PeriodicClock, WaitStrategy, now_ns};

#[global_allocator]
static GLOBAL: counting_alloc::Counting = counting_alloc::Counting;

fn experiment(file: &str, name: String) -> Experiment {
    let path = common::repo_path(&format!("configs/{file}"));
    let over = Overrides {
        clock: Some(ClockMode::Lockstep),
        ..Default::default()
    };
    let mut exp = Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"));
    exp.name = name;
    exp
}

/// Steps the controller until it answered one more state (a step may see
/// only a repeat, or time out). Allocation-free.
fn answer(ctrl: &mut ControllerLoop) {
    let before = ctrl.ticks();
    for _ in 0..10_000 {
        assert_eq!(ctrl.step().expect("controller step"), Flow::Continue);
        if ctrl.ticks() > before {
            return;
        }
    }
    panic!("the controller answered nothing");
}

/// The plant's start-up handshake with the controller in this thread:
/// state 0 offered, answered, taken.
fn handshake(plant: &mut PlantLoop, ctrl: &mut ControllerLoop) {
    assert_eq!(plant.offer(0).expect("offer"), Offer::Waiting);
    answer(ctrl);
    assert!(plant.handshake().expect("handshake"));
}

fn ticks_allocate(file: &str, tag: &str, strategy: WaitStrategy) -> u64 {
    let exp = experiment(file, format!("alloc_{tag}_{}", std::process::id()));
    ticks_allocate_in(exp, strategy, 20)
}

/// [`ticks_allocate`] of an experiment, after `warmup` ticks.
fn ticks_allocate_in(exp: Experiment, strategy: WaitStrategy, warmup: u64) -> u64 {
    assert!(exp.ticks > 500, "{}: {} ticks", exp.name, exp.ticks);
    // A subscriber on the log services, as the recorder has.
    let run = torqueloop::ipc::RunIdentity::random();
    let recorder = TelemetrySubscriber::create(&exp.name, &run, "recorder").expect("recorder");
    let opts = LoopOptions {
        run: Some(run),
        ..LoopOptions::default()
    };
    let mut plant = PlantLoop::new(&exp, &opts).expect("plant loop");
    let mut ctrl = ControllerLoop::new(&exp, &opts).expect("controller loop");
    ctrl.set_strategy(strategy);
    handshake(&mut plant, &mut ctrl);
    let mut clock = PeriodicClock::new(20_000);
    // Realtime and lockstep steps by turns: both ways of awaiting the
    // command are counted.
    let mut tick = |k: u64, plant: &mut PlantLoop, ctrl: &mut ControllerLoop| {
        let wait = if k.is_multiple_of(2) {
            CommandWait::Poll(clock.wait_next())
        } else {
            CommandWait::Answer
        };
        assert_eq!(plant.step(wait).expect("plant step"), Flow::Continue);
        answer(ctrl);
    };
    for k in 0..warmup {
        tick(k, &mut plant, &mut ctrl);
    }
    let touching = |plant: &PlantLoop| plant.core().contact_record().active != 0;
    let contact_before = touching(&plant);
    let mut in_contact = 0;
    let n = allocations_in(|| {
        for k in 0..200 {
            tick(k, &mut plant, &mut ctrl);
            in_contact += touching(&plant) as u32;
        }
    });
    if !exp.environment.is_empty() {
        assert!(contact_before, "in contact when counting starts");
        assert!(in_contact > 100, "in contact for {in_contact} of 200 ticks");
    }
    // The records really went through: the recorder's subscriber has them
    // (the forwarder threads publish them within a few ms).
    std::thread::sleep(std::time::Duration::from_millis(50));
    let mut batches = 0;
    recorder.drain(|_| batches += 1).expect("drain");
    assert!(batches > 0, "telemetry reached the subscriber");
    // A law with a parameter estimate sends it on its own service, the
    // others send nothing there.
    let mut estimates = 0;
    recorder
        .drain_estimates(|_| estimates += 1)
        .expect("drain estimates");
    let estimating = exp
        .build_controller()
        .expect("law")
        .parameter_estimate()
        .is_some();
    assert_eq!(
        estimates > 0,
        estimating,
        "{}: {estimates} estimate batches",
        exp.name
    );
    // (A subscriber that stays would be waited for, to acknowledge.)
    drop(recorder);
    let answered = ctrl.ticks();
    let c = ctrl.finish(None).expect("controller outcome");
    let p = plant.finish(None, 0).expect("plant outcome");
    assert_eq!(p.summary.ticks, warmup + 200);
    assert_eq!(p.summary.missed_commands, 0);
    assert_eq!(p.summary.safe_mode_entries, 0);
    assert_eq!((answered, c.ticks), (warmup + 201, warmup + 201));
    n
}

#[test]
fn closed_loop_ticks_do_not_allocate() {
    for (file, tag) in [
        ("panda_opspace_circle.toml", "opspace"),
        ("planar2r_circle_computed_torque.toml", "ct_ik"),
        ("puma560_pd_gravity.toml", "pdg"),
        ("ur5_cartesian_pd.toml", "cpd"),
        ("panda_payload_mismatch.toml", "ct"),
        ("panda_payload_adaptive.toml", "adapt"),
    ] {
        assert_eq!(
            ticks_allocate(file, tag, WaitStrategy::Spin),
            0,
            "{file}: allocations in 200 spin ticks"
        );
    }
    for strategy in [
        WaitStrategy::Event,
        WaitStrategy::Hybrid { margin_ns: 10_000 },
    ] {
        let n = ticks_allocate(
            "panda_opspace_circle.toml",
            &format!("{strategy:?}").to_lowercase()[..5],
            strategy,
        );
        assert_eq!(n, 0, "{strategy:?}: allocations in 200 ticks");
    }
}

/// With contact active: the Panda's circle runs into one of four walls
/// 2 cm around its start (the circle leaves the start in some horizontal
/// direction), with a force/torque sensor at the flange. Counted once
/// the tool is pressing a wall.
#[test]
fn closed_loop_ticks_with_contact_do_not_allocate() {
    let path = common::repo_path("configs/panda_opspace_circle.toml");
    let base = std::fs::read_to_string(&path).unwrap();
    let over = Overrides {
        clock: Some(ClockMode::Lockstep),
        ..Default::default()
    };
    let free = Experiment::from_str(&base, &path, &over).unwrap_or_else(|e| panic!("{e}"));
    let m = &free.plant_model;
    let mut data = torqueloop::dynamics::Data::new(m);
    torqueloop::dynamics::forward_kinematics(m, &mut data, &free.q0);
    let start = data.o_m_f[m.ee_frame].trans;
    let mut text = base.clone();
    for (axis, sign) in [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)] {
        let mut point = [start.x, start.y, start.z];
        point[axis] += sign * 0.02;
        let mut normal = [0.0; 3];
        normal[axis] = -sign;
        text.push_str(&format!(
            "\n[[environment.plane]]\nframe = \"panda_link8\"\npoint = {point:?}\n\
             normal = {normal:?}\nstiffness = 1.0e4\ndamping = 50.0\nfriction = 0.2\n"
        ));
    }
    text.push_str("\n[sensor]\nframe = \"panda_link8\"\n");
    let mut exp = Experiment::from_str(&text, &path, &over).unwrap_or_else(|e| panic!("{e}"));
    exp.name = format!("alloc_contact_{}", std::process::id());
    assert_eq!(exp.environment.planes.len(), 4);
    // ticks until the circle reaches a wall: the plant alone, same
    // controller, in process
    let mut core =
        torqueloop::process::PlantCore::new(&torqueloop::process::PlantSetup::of(&exp), 0.0);
    let mut ctrl = ControllerCore::new(exp.build_controller().unwrap());
    let mut first = None;
    for k in 0..exp.ticks {
        let cmd = *ctrl.answer(core.state(), 0);
        core.tick(Some(&cmd));
        if core.contact_record().active != 0 {
            first = Some(k);
            break;
        }
    }
    let first = first.expect("the circle reaches a wall");
    let n = ticks_allocate_in(exp, WaitStrategy::Spin, first + 50);
    assert_eq!(n, 0, "allocations in 200 ticks with contact");
}

/// The watchdog, safe mode (every reaction), rejected commands, a dead
/// controller, the dead-node monitor's atomics, the handshake check and
/// the multi-entry command scan on a miss: none of it allocates per tick
/// of the real plant step. The controller side is made by hand here, to
/// send what a controller should not.
#[test]
fn safe_mode_ticks_do_not_allocate() {
    use torqueloop::process::core::handshake_of;
    use torqueloop::safety::{Reaction, Resume};
    for (reaction, tag) in [
        (Reaction::Damp, "damp"),
        (Reaction::Hold, "hold"),
        (Reaction::Zero, "zero"),
    ] {
        let mut exp = experiment(
            "panda_opspace_circle.toml",
            format!("alloc_safe_{tag}_{}", std::process::id()),
        );
        exp.safety.reaction = reaction;
        exp.safety.resume = Resume::Auto;
        exp.safety.resume_ticks = 5;
        exp.safety.watchdog_ticks = 3;
        let mut plant = PlantLoop::new(&exp, &LoopOptions::default()).expect("plant loop");
        let ctrl_ep = Endpoint::builder(&exp.name)
            .node_name("controller")
            .events(true)
            .create()
            .expect("controller endpoint");
        let (state_sub, cmd_pub) = ctrl_ep.controller_ports().expect("controller ports");
        let expected = handshake_of(&exp);
        let effort = exp.plant_model.joints[0].limits.effort;
        let mut ctrl = ControllerCore::new(exp.build_controller().expect("controller"));
        // Handshake: state 0 offered and answered.
        assert_eq!(plant.offer(0).expect("offer"), Offer::Waiting);
        let WaitOutcome::Received(s0) = state_sub.wait_timeout(WaitStrategy::Spin, 1_000_000_000)
        else {
            panic!("no state 0")
        };
        let c0 = ctrl.answer(&s0, now_ns());
        cmd_pub.publish_now(c0).expect("publish command");
        assert!(plant.handshake().expect("handshake"));
        let mut clock = PeriodicClock::new(20_000);
        assert_eq!(
            plant
                .step(CommandWait::Poll(clock.wait_next()))
                .expect("plant step"),
            Flow::Continue
        );
        let mut tick = |k: u64, plant: &mut PlantLoop, ctrl: &mut ControllerCore| {
            let WaitOutcome::Received(s) =
                state_sub.wait_timeout(WaitStrategy::Spin, 1_000_000_000)
            else {
                panic!("no state")
            };
            assert!(s.handshake() == expected);
            let phase = k % 40;
            let cmd = ctrl.answer(&s, now_ns());
            match phase {
                10 => cmd.tau[0] = f64::NAN,
                20 => cmd.tau[1] = 10.0 * effort,
                _ => {}
            }
            // phases 0..3: the controller is silent (the watchdog fires)
            if phase >= 3 {
                cmd.t_sent_ns = cmd_pub.publish_now(cmd).expect("publish command");
            }
            if phase == 30 {
                // what the step does when the monitor counts a death
                plant.core_mut().controller_died();
            }
            // a miss scans every command entry
            let flow = plant
                .step(CommandWait::Poll(clock.wait_next()))
                .expect("plant step");
            assert_eq!(flow, Flow::Continue);
        };
        for k in 0..40 {
            tick(k, &mut plant, &mut ctrl);
        }
        let before = plant.core().summary();
        let n = allocations_in(|| {
            for k in 0..400 {
                tick(k, &mut plant, &mut ctrl);
            }
        });
        let after = plant.core().summary();
        assert_eq!(n, 0, "{tag}: allocations in 400 ticks with safe mode");
        // Every fault was exercised: 10 rounds of watchdog, NaN, out of
        // range and a dead controller (entries or re-triggers), and
        // control resumed each time.
        assert!(
            after.safe_mode_entries - before.safe_mode_entries >= 30,
            "{after:?}"
        );
        assert_eq!(after.non_finite_commands - before.non_finite_commands, 10);
        assert_eq!(
            after.out_of_range_commands - before.out_of_range_commands,
            10
        );
        assert_eq!(after.controller_deaths - before.controller_deaths, 10);
        assert!(after.safe_mode_reasons.watchdog > before.safe_mode_reasons.watchdog);
        assert!(!after.ended_in_safe_mode, "{after:?}");
        assert!(after.final_q.iter().all(|q| q.is_finite()));
        let out = plant.finish(None, 0).expect("plant outcome");
        assert_eq!(out.summary.ticks, 441);
    }
}
