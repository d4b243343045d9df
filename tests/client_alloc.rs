//! A client's tick must not allocate, as the built-in controller's
//! (tests/alloc_loop.rs): `Client::next` (the wait for a state, the
//! handshake check, the repeat filter) and `Tick::answer` (the command, its
//! publish and the per-tick instruments with the telemetry push), with the
//! real plant loop over real iceoryx2 services in this thread, for a client
//! attached with the experiment file and one attached by name.

mod common;
#[path = "common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::allocations_in;
use torqueloop::client::{Client, ClientOptions};
use torqueloop::config::{Experiment, Overrides};
use torqueloop::dynamics::{Data, gravity};
use torqueloop::ipc::telemetry::TelemetrySubscriber;
use torqueloop::process::loops::{CommandWait, Flow, LoopOptions, Offer, PlantLoop};
use torqueloop::rt::{PeriodicClock, WaitStrategy};

#[global_allocator]
static GLOBAL: counting_alloc::Counting = counting_alloc::Counting;

/// One answer: the PD + gravity law of examples/pd_gravity_client.rs.
fn answer(client: &mut Client, model: &torqueloop::model::Model, data: &mut Data, tau: &mut [f64]) {
    let tick = client.next_tick().expect("next").expect("a state");
    let (q, qd) = (tick.q(), tick.qd());
    gravity(model, data, q);
    for i in 0..q.len() {
        tau[i] = 100.0 * (0.5 - q[i]) - 7.0 * qd[i] + data.g[i];
    }
    let reference = [0.5; 2];
    assert_eq!(
        tick.answer_with_reference(tau, &reference, &[0.0; 2])
            .expect("answer"),
        Flow::Continue
    );
}

fn client_ticks_allocate(tag: &str, by_name: bool) -> u64 {
    let dir = common::scratch_dir(&format!("client-alloc-{tag}"));
    let (cfg, name) = common::experiment_copy(&dir, "planar2r_pd_gravity.toml", tag, "");
    let exp = Experiment::load(&cfg, &Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
    let run = torqueloop::ipc::RunIdentity::random();
    let recorder = TelemetrySubscriber::create(&exp.name, &run, "recorder").expect("recorder");
    let opts = LoopOptions {
        run: Some(run),
        ..LoopOptions::default()
    };
    let mut plant = PlantLoop::new(&exp, &opts).expect("plant loop");
    let opts = if by_name {
        ClientOptions::name(&name).dof(2)
    } else {
        ClientOptions::config(&cfg)
    };
    let mut client = Client::connect(opts.wait(WaitStrategy::Spin)).expect("client");
    let model = exp.controller_model.clone();
    let mut data = Data::new(&model);
    let mut tau = vec![0.0; 2];

    assert_eq!(plant.offer(0).expect("offer"), Offer::Waiting);
    answer(&mut client, &model, &mut data, &mut tau);
    assert!(plant.handshake().expect("handshake"));
    let mut clock = PeriodicClock::new(20_000);
    let mut tick = |k: u64, plant: &mut PlantLoop, client: &mut Client| {
        let wait = if k.is_multiple_of(2) {
            CommandWait::Poll(clock.wait_next())
        } else {
            CommandWait::Answer
        };
        assert_eq!(plant.step(wait).expect("plant step"), Flow::Continue);
        answer(client, &model, &mut data, &mut tau);
    };
    for k in 0..20 {
        tick(k, &mut plant, &mut client);
    }
    let n = allocations_in(|| {
        for k in 0..200 {
            tick(k, &mut plant, &mut client);
        }
    });
    std::thread::sleep(std::time::Duration::from_millis(50));
    let mut batches = 0;
    recorder.drain(|_| batches += 1).expect("drain");
    assert!(batches > 0, "the client's records reached the recorder");
    drop(recorder);
    assert_eq!(client.ticks(), 221);
    assert_eq!(client.handshake().map(|h| h.dof), Some(2));
    let c = client.finish().expect("client outcome");
    let p = plant.finish(None, 0).expect("plant outcome");
    assert_eq!(c.ticks, 221);
    assert_eq!(p.summary.ticks, 220);
    assert_eq!(p.summary.missed_commands, 0);
    assert_eq!(p.refused, 0);
    n
}

#[test]
fn client_ticks_do_not_allocate() {
    assert_eq!(
        client_ticks_allocate("file", false),
        0,
        "allocations in 200 ticks of a client attached with the experiment file"
    );
    assert_eq!(
        client_ticks_allocate("name", true),
        0,
        "allocations in 200 ticks of a client attached by name"
    );
}
