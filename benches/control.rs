//! Per-tick cost of each shipped experiment's controller
//! (`ControllerCore::answer`: control law + command packing, no IPC) and of
//! one plant tick; the plant's step with contact active against the same
//! step in free space (`plant_step/*`); the contact laws with their
//! observer (`contact_control/*`). Run: `cargo bench --bench control`.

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
    contact_control(c);
}

/// `sim::Plant::step` (RK4, 1 kHz) of the Panda pressing a table (the
/// tool starts 1 mm above a floor and is pushed down by 20 N on top of
/// gravity compensation, `τ = g(q₀) + J(q₀)ᵀ f`, until it touches; with
/// friction on the floor), one contact plane and four (the floor and three
/// planes out of reach), against the same state without an environment,
/// and with the sensor reading.
fn contact(c: &mut Criterion) {
    use torqueloop::dynamics::{self, Data};
    use torqueloop::sim::{Environment, PlaneConfig, Plant, PlantOptions};
    let model = common::robot("panda");
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
    // the Panda's ready pose (configs/panda_opspace_circle.toml)
    let q0 = [
        0.0,
        -FRAC_PI_4,
        0.0,
        -3.0 * FRAC_PI_4,
        0.0,
        FRAC_PI_2,
        FRAC_PI_4,
    ];
    let mut d = Data::new(&model);
    dynamics::forward_kinematics(&model, &mut d, &q0);
    let ee = d.o_m_f[model.ee_frame].trans;
    let frame = model.frames[model.ee_frame].name.clone();
    let plane = |normal: [f64; 3], point: [f64; 3]| PlaneConfig {
        frame: frame.clone(),
        point,
        normal,
        stiffness: 1e4,
        damping: 30.0,
        friction: 0.3,
        slip_velocity: 0.01,
        radius: 0.0,
    };
    let floor = plane([0.0, 0.0, 1.0], [ee.x, ee.y, ee.z - 1e-3]);
    let far = [
        plane([-1.0, 0.0, 0.0], [ee.x + 1.0, 0.0, 0.0]),
        plane([1.0, 0.0, 0.0], [ee.x - 1.0, 0.0, 0.0]),
        plane([0.0, -1.0, 0.0], [0.0, ee.y + 1.0, 0.0]),
    ];
    let opts = PlantOptions::default();
    let h = 1e-3;
    let with = |planes: &[PlaneConfig], sensor: bool| {
        let env = Environment::new(&model, planes, &q0, opts.integrator, h)
            .unwrap_or_else(|e| panic!("{e:?}"));
        Plant::new(model.clone(), opts, &q0).with_environment(env, sensor.then_some(model.ee_frame))
    };
    let mut one = with(std::slice::from_ref(&floor), false);
    let mut tau = [0.0; 7];
    one.gravity_torque(&mut tau);
    dynamics::frame_jacobian(
        &model,
        &mut d,
        &q0,
        model.ee_frame,
        dynamics::ReferenceFrame::LocalWorldAligned,
    );
    for (i, t) in tau.iter_mut().enumerate() {
        *t -= 20.0 * d.jacobian[(2, i)];
    }
    for _ in 0..2000 {
        one.step(&tau, h);
        if one.contacts()[0].active && one.contacts()[0].normal_force > 1.0 {
            break;
        }
    }
    // pressing for a while
    for _ in 0..50 {
        one.step(&tau, h);
    }
    assert!(one.contacts()[0].active, "the tool presses the floor");
    let settle = |mut p: Plant| {
        p.q.copy_from(&one.q);
        p.qd.copy_from(&one.qd);
        p
    };
    let mut four_planes = vec![floor.clone()];
    four_planes.extend(far.iter().cloned());
    let cases = [
        ("free", settle(Plant::new(model.clone(), opts, &q0))),
        ("one_plane", one.clone()),
        (
            "one_plane_sensor",
            settle(with(std::slice::from_ref(&floor), true)),
        ),
        ("four_planes", settle(with(&four_planes, false))),
    ];
    let mut g = c.benchmark_group("plant_step");
    for (name, plant) in cases {
        g.bench_function(format!("panda_rk4/{name}"), |b| {
            b.iter_batched_ref(
                || plant.clone(),
                |p| {
                    p.step(black_box(&tau), h);
                    black_box(p.q[0] + p.sensor_wrench().map_or(0.0, |w| w[2]))
                },
                criterion::BatchSize::SmallInput,
            )
        });
    }
    g.finish();
}

/// The contact laws through `ControllerCore::of` (the law, the momentum
/// observer of `[observer]` and the sensor hand-over), in contact (1.5 s
/// into the run), and the observer's update alone on the Panda.
fn contact_control(c: &mut Criterion) {
    let mut g = c.benchmark_group("contact_control");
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
