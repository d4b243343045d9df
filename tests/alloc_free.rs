//! The hot-path dynamics must not allocate: a counting global allocator
//! (per thread, so parallel tests do not disturb each other) proves that
//! RNEA, CRBA, ABA, the frame Jacobian, J̇q̇, Λ and the full operational-space
//! terms, IK and an RK4 step allocate nothing once `Data` exists; nor do
//! the regressors and the Coriolis matrix once `RegressorData` exists, nor
//! the adaptive control law's tick, nor the contact laws' ticks with the
//! momentum observer.

mod common;
#[path = "common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::allocations_in;
use torqueloop::dynamics::{self, Data, OpSpaceBlock, ReferenceFrame, RegressorData};
use torqueloop::sim::{Integrator, IntegratorWorkspace};

#[global_allocator]
static GLOBAL: counting_alloc::Counting = counting_alloc::Counting;

#[test]
fn dynamics_hot_path_does_not_allocate() {
    for name in common::ROBOTS {
        let model = common::robot(name);
        let n = model.dof();
        let mut data = Data::new(&model);
        let q = common::pseudo_random(1, n, -1.0, 1.0);
        let qd = common::pseudo_random(2, n, -1.0, 1.0);
        let qdd = common::pseudo_random(3, n, -1.0, 1.0);
        let tau = common::pseudo_random(4, n, -5.0, 5.0);
        let ee = model.ee_frame;
        let block = OpSpaceBlock::linear_for(&model);
        let mut qs = q.clone();
        let mut qds = qd.clone();
        let mut ws = IntegratorWorkspace::new(n);
        let target = {
            dynamics::forward_kinematics(&model, &mut data, &qdd);
            data.o_m_f[ee]
        };
        let mut q_ik = q.clone();
        let mut rd = RegressorData::new(&model);
        let estimated: Vec<bool> = (0..n).map(|i| i + 1 == n).collect();
        let count = allocations_in(|| {
            for _ in 0..3 {
                dynamics::joint_torque_regressor(&model, &mut rd, &q, &qd, &qdd);
                dynamics::slotine_li_regressor(&model, &mut rd, &q, &qd, &qdd, &tau);
                dynamics::slotine_li_torque(&model, &mut rd, &q, &qd, &qdd, &tau);
                dynamics::slotine_li_split(&model, &mut rd, &q, &qd, &qdd, &tau, &estimated);
                dynamics::coriolis_matrix(&model, &mut rd, &q, &qd);
                dynamics::rnea(&model, &mut data, &q, &qd, &qdd);
                dynamics::gravity(&model, &mut data, &q);
                dynamics::coriolis(&model, &mut data, &q, &qd);
                dynamics::crba(&model, &mut data, &q);
                dynamics::factorize_mass_matrix(&mut data);
                dynamics::aba(&model, &mut data, &q, &qd, &tau);
                dynamics::frame_jacobian(
                    &model,
                    &mut data,
                    &q,
                    ee,
                    ReferenceFrame::LocalWorldAligned,
                );
                dynamics::frame_jacobian(&model, &mut data, &q, ee, ReferenceFrame::Local);
                dynamics::frame_classical_acceleration(&model, &mut data, &q, &qd, None, ee);
                let _ = dynamics::operational_space_inertia(&model, &mut data, &q, ee, block, 0.0);
                let _ = dynamics::operational_space(&model, &mut data, &q, &qd, ee, block, 1e-3);
                if n >= 6 {
                    let _ = dynamics::operational_space_inertia(
                        &model,
                        &mut data,
                        &q,
                        ee,
                        OpSpaceBlock::Full,
                        0.0,
                    );
                }
                dynamics::manipulability(&data, block);
                let opts = dynamics::ik::IkOptions {
                    block,
                    max_iterations: 20,
                    ..Default::default()
                };
                dynamics::ik::ik_dls(&model, &mut data, ee, &target, &mut q_ik, &opts);
                Integrator::Rk4.step(&mut qs, &mut qds, 1e-3, &mut ws, |q, qd, out| {
                    let a = dynamics::aba(&model, &mut data, q, qd, &tau);
                    out.copy_from_slice(a.as_slice());
                });
                Integrator::SemiImplicitEuler.step(
                    &mut qs,
                    &mut qds,
                    1e-3,
                    &mut ws,
                    |q, qd, out| {
                        let a = dynamics::aba(&model, &mut data, q, qd, &tau);
                        out.copy_from_slice(a.as_slice());
                    },
                );
            }
        });
        assert_eq!(
            count, 0,
            "{name}: {count} allocations in the dynamics hot path"
        );
    }
}

/// The adaptive law's tick (reference, regressor, torque, adaptation
/// step, projection) on the shipped experiments, payload and all bodies.
#[test]
fn adaptive_law_ticks_do_not_allocate() {
    use torqueloop::config::{Experiment, Overrides};
    use torqueloop::control::{ControlOutput, ControllerConfig, build_controller};
    for file in [
        "planar2r_payload_adaptive.toml",
        "panda_payload_adaptive.toml",
    ] {
        let path = common::repo_path("configs").join(file);
        let exp = Experiment::load(&path, &Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
        let ControllerConfig::Adaptive(mut cfg) = exp.controller.clone() else {
            panic!("{file}: not adaptive");
        };
        for adapt in ["payload", "all"] {
            cfg.adapt = torqueloop::control::AdaptSet::Keyword(adapt.into());
            cfg.lower = None;
            let reference = exp.reference().unwrap_or_else(|e| panic!("{e}"));
            let mut c = build_controller(
                &ControllerConfig::Adaptive(cfg.clone()),
                exp.controller_model.clone(),
                reference,
            )
            .unwrap_or_else(|e| panic!("{e}"));
            let n = c.dof();
            let mut out = ControlOutput::new(n);
            let q = common::pseudo_random(5, n, -0.5, 0.5);
            let qd = common::pseudo_random(6, n, -0.5, 0.5);
            c.compute(0.0, &q, &qd, &mut out);
            let count = allocations_in(|| {
                for k in 1..100 {
                    c.compute(k as f64 * 1e-3, &q, &qd, &mut out);
                }
            });
            assert_eq!(count, 0, "{file}, adapt = {adapt}: {count} allocations");
            let est = c.parameter_estimate().expect("the law estimates");
            assert_eq!(est.values.len(), est.names.len());
        }
    }
}

/// A plant step with contact active (a box of six planes 2 mm around the
/// end effector, which falls into one of them under gravity; a sensor at
/// the end effector), RK4 and semi-implicit Euler, substeps: the contact
/// law at every integrator stage, the contact states and the sensor
/// reading allocate nothing.
#[test]
fn plant_steps_with_contact_do_not_allocate() {
    use torqueloop::sim::{Environment, PlaneConfig, Plant, PlantOptions};
    for name in common::ROBOTS {
        let model = common::robot(name);
        let n = model.dof();
        let q0 = common::pseudo_random(7, n, -0.5, 0.5);
        let mut data = Data::new(&model);
        dynamics::forward_kinematics(&model, &mut data, &q0);
        let ee = data.o_m_f[model.ee_frame].trans;
        let frame = model.frames[model.ee_frame].name.clone();
        let planes: Vec<PlaneConfig> = (0..6)
            .map(|k| {
                let mut normal = [0.0; 3];
                normal[k / 2] = if k % 2 == 0 { 1.0 } else { -1.0 };
                let mut point = [ee.x, ee.y, ee.z];
                point[k / 2] -= normal[k / 2] * 2e-3;
                PlaneConfig {
                    frame: frame.clone(),
                    point,
                    normal,
                    stiffness: 1e3,
                    damping: 5.0,
                    friction: 0.3,
                    slip_velocity: 0.01,
                    radius: 0.0,
                }
            })
            .collect();
        for (integrator, substeps) in [(Integrator::Rk4, 1), (Integrator::SemiImplicitEuler, 4)] {
            let opts = PlantOptions {
                integrator,
                substeps,
                ..Default::default()
            };
            let env = Environment::new(&model, &planes, &q0, integrator, 1e-3 / substeps as f64)
                .unwrap_or_else(|e| panic!("{name}: {e:?}"));
            let mut plant =
                Plant::new(model.clone(), opts, &q0).with_environment(env, Some(model.ee_frame));
            let tau = vec![0.0; n];
            plant.step(&tau, 1e-3);
            let mut touching = 0;
            let mut wrench = [0.0; 6];
            let count = allocations_in(|| {
                for _ in 0..300 {
                    plant.step(&tau, 1e-3);
                    touching += plant.contacts().iter().any(|c| c.active) as u32;
                    wrench = plant.sensor_wrench().unwrap_or_default();
                }
            });
            assert_eq!(count, 0, "{name}, {integrator:?}: {count} allocations");
            assert!(
                touching > 0,
                "{name}, {integrator:?}: no contact in 300 steps"
            );
            assert!(wrench.iter().all(|v| v.is_finite()));
        }
    }
}

/// The contact laws' ticks (`cartesian_impedance`, `hybrid_force` and
/// `admittance` with the sensor and with the observer) through the controller core, which also
/// runs the momentum observer and hands the law the sensor wrench: states
/// from the plant in contact, only the controller's answers counted.
#[test]
fn contact_law_ticks_and_the_observer_do_not_allocate() {
    use torqueloop::config::{ClockMode, Experiment, Overrides};
    use torqueloop::control::{ControllerConfig, ForceSource};
    use torqueloop::process::{ControllerCore, PlantCore, PlantSetup};
    let over = Overrides {
        clock: Some(ClockMode::Lockstep),
        ..Default::default()
    };
    for (file, observer) in [
        ("planar2r_hybrid_wall.toml", false),
        ("planar2r_hybrid_wall.toml", true),
        ("panda_wiping.toml", false),
        ("panda_impedance_wall.toml", false),
        ("panda_admittance_wall.toml", false),
        ("panda_admittance_wall.toml", true),
    ] {
        let path = common::repo_path("configs").join(file);
        let mut exp = Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"));
        if observer {
            match &mut exp.controller {
                ControllerConfig::HybridForce(c) => c.force_source = ForceSource::Observer,
                ControllerConfig::Admittance(c) => c.force_source = ForceSource::Observer,
                _ => panic!("{file}: not a force law"),
            }
        }
        let mut plant = PlantCore::new(&PlantSetup::of(&exp), 0.0);
        let mut ctrl = ControllerCore::of(&exp).unwrap_or_else(|e| panic!("{e}"));
        assert!(ctrl.tau_ext_estimate().is_some(), "{file}: [observer]");
        let mut count = 0;
        let mut contact_ticks = 0;
        for k in 0..exp.ticks.min(1500) {
            let state = *plant.state();
            let cmd = if k < 2 {
                *ctrl.answer(&state, 0)
            } else {
                let mut cmd = None;
                count += allocations_in(|| cmd = Some(*ctrl.answer(&state, 0)));
                cmd.expect("answered")
            };
            contact_ticks += ctrl.output().in_contact as u32;
            plant.tick(Some(&cmd));
        }
        assert_eq!(
            count, 0,
            "{file} (observer: {observer}): {count} allocations"
        );
        if matches!(exp.controller.law(), "hybrid_force" | "admittance") {
            assert!(
                contact_ticks > 100,
                "{file}: {contact_ticks} ticks in contact"
            );
        }
    }
}

#[test]
fn the_counter_sees_allocations() {
    // Guards the test above against a counter that never counts.
    let count = allocations_in(|| {
        let v: Vec<u8> = Vec::with_capacity(std::hint::black_box(16));
        std::hint::black_box(v);
    });
    assert_eq!(count, 1);
}
