//! Thread-CPU-time harness for A/B decisions on a shared machine.
//!
//! Criterion measures wall-clock time, which on a machine loaded by other
//! builds mostly measures the scheduler. This binary times batches of calls
//! with `CLOCK_THREAD_CPUTIME_ID` (time the thread actually ran; cache and
//! frequency effects of the load remain) and prints, per function, the
//! median over the batches of the per-call ns. Build once per version
//! (`cargo bench --bench cpu_ab --no-run`), copy the binaries, and run the
//! old and new ones alternately with `tools/pinocchio_bench/ab_cpu.sh`,
//! which forms per-pair ratios and their median.
//!
//! `cpu_ab [FILTER] [--batches B] [--calls K]`: functions whose name
//! contains FILTER (default all), B batches (default 200) of K calls
//! (default 200) each. Output: `name median_ns_per_call` lines.

use std::hint::black_box;

#[path = "../tests/common/mod.rs"]
mod common;

use torqueloop::config::{ClockMode, Experiment, Overrides};
use torqueloop::dynamics::{self, Data, OpSpaceBlock, ReferenceFrame};
use torqueloop::process::{ControllerCore, PlantCore, PlantSetup};

const INPUTS: usize = 1000;

fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec out-pointer; the clock id is a constant.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

struct Opts {
    filter: String,
    batches: usize,
    calls: usize,
}

/// Times `f` (one call per invocation): a warm-up batch, then
/// `opts.batches` batches of `opts.calls` calls; prints the median ns/call.
fn run(opts: &Opts, name: &str, mut f: impl FnMut()) {
    if !name.contains(&opts.filter) {
        return;
    }
    for _ in 0..opts.calls {
        f();
    }
    let mut per_call: Vec<f64> = (0..opts.batches)
        .map(|_| {
            let t0 = thread_cpu_ns();
            for _ in 0..opts.calls {
                f();
            }
            (thread_cpu_ns() - t0) as f64 / opts.calls as f64
        })
        .collect();
    per_call.sort_by(f64::total_cmp);
    println!("{name} {:.1}", per_call[per_call.len() / 2]);
}

fn samples(seed: u64, n: usize, lo: f64, hi: f64) -> Vec<Vec<f64>> {
    let flat = common::pseudo_random(seed, n * INPUTS, lo, hi);
    flat.chunks(n).map(<[f64]>::to_vec).collect()
}

/// The inputs of `benches/dynamics.rs` (same seeds and ranges).
fn dynamics(opts: &Opts, name: &str) {
    let model = common::robot(name);
    let n = model.dof();
    let mut data = Data::new(&model);
    let (lo, hi): (Vec<f64>, Vec<f64>) = model
        .joints
        .iter()
        .map(|j| (j.limits.lower.max(-3.0), j.limits.upper.min(3.0)))
        .unzip();
    let qs: Vec<Vec<f64>> = samples(1, n, 0.0, 1.0)
        .into_iter()
        .map(|u| {
            u.iter()
                .enumerate()
                .map(|(k, x)| lo[k] + x * (hi[k] - lo[k]))
                .collect()
        })
        .collect();
    let qds = samples(2, n, -2.0, 2.0);
    let qdds = samples(3, n, -5.0, 5.0);
    let taus = samples(4, n, -20.0, 20.0);
    let ee = model.ee_frame;
    let block = OpSpaceBlock::linear_for(&model);
    let mut k = 0usize;
    let mut next = move || {
        k = (k + 1) % INPUTS;
        k
    };
    let m = &model;
    run(opts, &format!("{name}/crba"), || {
        let i = next();
        black_box(dynamics::crba(m, &mut data, &qs[i])[(0, 0)]);
    });
    run(opts, &format!("{name}/rnea"), || {
        let i = next();
        black_box(dynamics::rnea(m, &mut data, &qs[i], &qds[i], &qdds[i])[0]);
    });
    run(opts, &format!("{name}/aba"), || {
        let i = next();
        black_box(dynamics::aba(m, &mut data, &qs[i], &qds[i], &taus[i])[0]);
    });
    run(opts, &format!("{name}/frame_jacobian"), || {
        let i = next();
        dynamics::frame_jacobian(m, &mut data, &qs[i], ee, ReferenceFrame::LocalWorldAligned);
        black_box(data.jacobian[(0, 0)]);
    });
    run(opts, &format!("{name}/jdot_qd"), || {
        let i = next();
        black_box(
            dynamics::frame_classical_acceleration(m, &mut data, &qs[i], &qds[i], None, ee)[0],
        );
    });
    run(opts, &format!("{name}/lambda_linear"), || {
        let i = next();
        let r = dynamics::operational_space_inertia(m, &mut data, &qs[i], ee, block, 0.0);
        black_box((r.is_ok(), data.lambda[(0, 0)]));
    });
    if n >= 6 {
        run(opts, &format!("{name}/lambda_full"), || {
            let i = next();
            let r = dynamics::operational_space_inertia(
                m,
                &mut data,
                &qs[i],
                ee,
                OpSpaceBlock::Full,
                0.0,
            );
            black_box((r.is_ok(), data.lambda[(0, 0)]));
        });
    }
}

/// One experiment's controller and plant tick, the states of
/// `benches/control.rs` (500 closed-loop ticks in). The plant ticks on from
/// a fresh copy of that state every batch.
fn ticks(opts: &Opts, file: &str) {
    let want_ctrl = format!("tick/controller/{file}");
    let want_plant = format!("tick/plant/{file}");
    if !want_ctrl.contains(&opts.filter) && !want_plant.contains(&opts.filter) {
        return;
    }
    let path = common::repo_path(&format!("configs/{file}.toml"));
    let over = Overrides {
        clock: Some(ClockMode::Lockstep),
        ..Default::default()
    };
    let exp = Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"));
    let mut plant = PlantCore::new(&PlantSetup::of(&exp), 0.0);
    let mut ctrl = ControllerCore::new(exp.build_controller().unwrap_or_else(|e| panic!("{e}")));
    for _ in 0..500 {
        let s = *plant.state();
        let cmd = *ctrl.answer(&s, 0);
        plant.tick(Some(&cmd));
    }
    let state = *plant.state();
    run(opts, &want_ctrl, || {
        black_box(ctrl.answer(black_box(&state), 0).tau[0]);
    });
    if !want_plant.contains(&opts.filter) {
        return;
    }
    // The plant: K ticks from the initial state per batch, a fresh plant
    // (built outside the timed region) each batch, as criterion's
    // `iter_batched_ref` in benches/control.rs times one tick of a fresh plant.
    let cmd = *ctrl.answer(&state, 0);
    let mut per_call: Vec<f64> = Vec::with_capacity(opts.batches);
    for b in 0..=opts.batches {
        let mut p = PlantCore::new(&PlantSetup::of(&exp), 0.0);
        let t0 = thread_cpu_ns();
        for _ in 0..opts.calls {
            let mut c = cmd;
            c.answers_seq = p.state().seq;
            black_box(p.tick(Some(&c)).q[0]);
        }
        let dt = (thread_cpu_ns() - t0) as f64 / opts.calls as f64;
        if b > 0 {
            per_call.push(dt);
        }
    }
    per_call.sort_by(f64::total_cmp);
    println!("{want_plant} {:.1}", per_call[per_call.len() / 2]);
}

fn main() {
    let mut opts = Opts {
        filter: String::new(),
        batches: 200,
        calls: 200,
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--bench" => {}
            "--batches" => {
                opts.batches = args
                    .next()
                    .and_then(|s| s.parse().ok())
                    .expect("--batches N")
            }
            "--calls" => opts.calls = args.next().and_then(|s| s.parse().ok()).expect("--calls N"),
            f => opts.filter = f.to_string(),
        }
    }
    for name in ["panda", "ur5", "puma560", "planar2r"] {
        dynamics(&opts, name);
    }
    for file in ["panda_opspace_circle", "ur5_cartesian_pd"] {
        ticks(&opts, file);
    }
}
