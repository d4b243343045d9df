//! One closed-loop tick — plant step, controller step, and the IPC publish
//! and receive on both sides — must not allocate, for every control law.
//! Both ends run in this thread over real iceoryx2 services (a counting
//! allocator sees every allocation of the thread).

mod common;
#[path = "common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::allocations_in;
use torqueloop::config::{ClockMode, Experiment, Overrides};
use torqueloop::ipc::{Endpoint, WaitOutcome};
use torqueloop::process::{ControllerCore, PlantCore};
use torqueloop::rt::{WaitStrategy, now_ns};

#[global_allocator]
static GLOBAL: counting_alloc::Counting = counting_alloc::Counting;

fn ticks_allocate(file: &str, tag: &str, strategy: WaitStrategy) -> u64 {
    let path = common::repo_path(&format!("configs/{file}"));
    let over = Overrides {
        clock: Some(ClockMode::Lockstep),
        ..Default::default()
    };
    let mut exp = Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"));
    exp.name = format!("alloc_{tag}_{}", std::process::id());
    let plant_ep = Endpoint::builder(&exp.name)
        .node_name("plant")
        .create()
        .expect("plant endpoint");
    let ctrl_ep = Endpoint::builder(&exp.name)
        .node_name("controller")
        .create()
        .expect("controller endpoint");
    let (state_pub, cmd_sub) = plant_ep.plant_ports().expect("plant ports");
    let (state_sub, cmd_pub) = ctrl_ep.controller_ports().expect("controller ports");
    let mut plant = PlantCore::new(&exp, 0.0);
    let mut ctrl = ControllerCore::new(exp.build_controller().expect("controller"));
    let mut clock = torqueloop::rt::PeriodicClock::new(20_000);
    let mut tick = |plant: &mut PlantCore, ctrl: &mut ControllerCore| {
        clock.wait_next();
        state_pub.publish_now(plant.state()).expect("publish state");
        let WaitOutcome::Received(s) = state_sub.wait_timeout(strategy, 1_000_000_000) else {
            panic!("no state")
        };
        let cmd = ctrl.answer(&s, now_ns());
        cmd_pub.publish_now(cmd).expect("publish command");
        let WaitOutcome::Received(c) =
            cmd_sub.wait_for_answer_timeout(s.seq, strategy, 1_000_000_000)
        else {
            panic!("no command")
        };
        plant.tick(Some(&c), 0);
    };
    for _ in 0..20 {
        tick(&mut plant, &mut ctrl);
    }
    let n = allocations_in(|| {
        for _ in 0..200 {
            tick(&mut plant, &mut ctrl);
        }
    });
    assert_eq!(plant.summary().missed_commands, 0);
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
