//! Per-tick cost of each shipped experiment's controller
//! (`ControllerCore::answer`: control law + command packing, no IPC) and of
//! one plant tick; the contact laws with their observer (group `contact`).
//! Run: `cargo bench --bench control`.

use std::hint::black_box;

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use torqueloop::config::{ClockMode, Experiment, Overrides};
use torqueloop::process::{ControllerCore, PlantCore, PlantSetup};

fn benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("tick");
    for file in [
        "panda_opspace_circle",
        "planar2r_circle_computed_torque",
        "puma560_pd_gravity",
        "ur5_cartesian_pd",
        "panda_payload_mismatch",
        "panda_payload_adaptive",
        "planar2r_payload_adaptive",
    ] {
        let path = common::repo_path(&format!("configs/{file}.toml"));
        let over = Overrides {
            clock: Some(ClockMode::Lockstep),
            ..Default::default()
        };
        let exp = Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"));
        let mut plant = PlantCore::new(&PlantSetup::of(&exp), 0.0);
        let mut ctrl =
            ControllerCore::new(exp.build_controller().unwrap_or_else(|e| panic!("{e}")));
        // Run into the trajectory so the state is not trivial.
        for _ in 0..500 {
            let s = *plant.state();
            let cmd = *ctrl.answer(&s, 0);
            plant.tick(Some(&cmd));
        }
        let state = *plant.state();
        g.bench_function(format!("controller/{file}"), |b| {
            b.iter(|| black_box(ctrl.answer(black_box(&state), 0).tau[0]))
        });
        let cmd = *ctrl.answer(&state, 0);
        g.bench_function(format!("plant/{file}"), |b| {
            b.iter_batched_ref(
                || PlantCore::new(&PlantSetup::of(&exp), 0.0),
                |p| {
                    let mut c = cmd;
                    c.answers_seq = p.state().seq;
                    black_box(p.tick(Some(&c)).q[0])
                },
                criterion::BatchSize::LargeInput,
            )
        });
    }
    g.finish();
    contact(c);
}

/// The contact laws through `ControllerCore::of` (the law, the momentum
/// observer of `[observer]` and the sensor hand-over), in contact (1.5 s
/// into the run), and the observer's update alone on the Panda.
fn contact(c: &mut Criterion) {
    let mut g = c.benchmark_group("contact");
    for file in [
        "planar2r_hybrid_wall",
        "panda_wiping",
        "panda_impedance_wall",
    ] {
        let path = common::repo_path(&format!("configs/{file}.toml"));
        let over = Overrides {
            clock: Some(ClockMode::Lockstep),
            ..Default::default()
        };
        let exp = Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"));
        let mut plant = PlantCore::new(&PlantSetup::of(&exp), 0.0);
        let mut ctrl = ControllerCore::of(&exp).unwrap_or_else(|e| panic!("{e}"));
        for _ in 0..1500 {
            let s = *plant.state();
            let cmd = *ctrl.answer(&s, 0);
            plant.tick(Some(&cmd));
        }
        assert!(
            plant.plant().contacts().iter().any(|c| c.active),
            "{file}: in contact"
        );
        let state = *plant.state();
        g.bench_function(format!("controller/{file}"), |b| {
            b.iter(|| black_box(ctrl.answer(black_box(&state), 0).tau[0]))
        });
        if file == "panda_wiping" {
            let mut obs = exp.build_observer().expect("[observer]");
            let n = exp.controller_model.dof();
            let (q, qd, tau) = (state.q(), state.qd(), &state.tau_applied[..n]);
            let mut t = state.t_plant;
            g.bench_function("observer/panda", |b| {
                b.iter(|| {
                    t += 1e-3;
                    black_box(obs.update(t, q, qd, tau)[0])
                })
            });
        }
    }
    g.finish();
}

criterion_group! {
    name = control_benches;
    config = Criterion::default().sample_size(30).warm_up_time(std::time::Duration::from_millis(300)).measurement_time(std::time::Duration::from_secs(1));
    targets = benches
}
criterion_main!(control_benches);
