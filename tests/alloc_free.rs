//! The hot-path dynamics must not allocate: a counting global allocator
//! (per thread, so parallel tests do not disturb each other) proves that
//! RNEA, CRBA, ABA, the frame Jacobian, J̇q̇, Λ and the full operational-space
//! terms, IK and an RK4 step allocate nothing once `Data` exists.

mod common;
#[path = "common/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::allocations_in;
use torqueloop::dynamics::{self, Data, OpSpaceBlock, ReferenceFrame};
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
        let count = allocations_in(|| {
            for _ in 0..3 {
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

#[test]
fn the_counter_sees_allocations() {
    // Guards the test above against a counter that never counts.
    let count = allocations_in(|| {
        let v: Vec<u8> = Vec::with_capacity(std::hint::black_box(16));
        std::hint::black_box(v);
    });
    assert_eq!(count, 1);
}
