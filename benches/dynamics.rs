//! Dynamics benchmarks, same protocol as the Pinocchio table in
//! `../shared/reference/README.md`: 1000 random inputs cycled, median time
//! per call. Run: `cargo bench --bench dynamics` (add `-- panda` to filter).

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use torqueloop::dynamics::{self, Data, OpSpaceBlock, ReferenceFrame};
use torqueloop::model::Model;

const INPUTS: usize = 1000;

fn load(name: &str) -> Model {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("configs/robots/{name}.toml"));
    torqueloop::model::robot_file::load_model(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// Deterministic uniform samples (splitmix64) in `[lo, hi)`.
fn samples(seed: u64, n: usize, lo: f64, hi: f64) -> Vec<Vec<f64>> {
    let mut s = seed;
    let mut next = move || {
        s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        lo + (hi - lo) * (z >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..INPUTS).map(|_| (0..n).map(|_| next()).collect()).collect()
}

fn bench_robot(c: &mut Criterion, name: &str) {
    let model = load(name);
    let n = model.dof();
    let mut data = Data::new(&model);
    let lo: Vec<f64> = model.joints.iter().map(|j| j.limits.lower.max(-3.0)).collect();
    let hi: Vec<f64> = model.joints.iter().map(|j| j.limits.upper.min(3.0)).collect();
    let qs: Vec<Vec<f64>> = samples(1, n, 0.0, 1.0)
        .into_iter()
        .map(|u| u.iter().enumerate().map(|(k, x)| lo[k] + x * (hi[k] - lo[k])).collect())
        .collect();
    let qds = samples(2, n, -2.0, 2.0);
    let qdds = samples(3, n, -5.0, 5.0);
    let taus = samples(4, n, -20.0, 20.0);
    let ee = model.ee_frame;
    let block = OpSpaceBlock::linear_for(&model);
    let mut g = c.benchmark_group(name);
    let mut k = 0usize;
    let mut next = || {
        k = (k + 1) % INPUTS;
        k
    };
    g.bench_function("rnea", |b| {
        b.iter(|| {
            let i = next();
            black_box(dynamics::rnea(&model, &mut data, &qs[i], &qds[i], &qdds[i])[0])
        })
    });
    g.bench_function("aba", |b| {
        b.iter(|| {
            let i = next();
            black_box(dynamics::aba(&model, &mut data, &qs[i], &qds[i], &taus[i])[0])
        })
    });
    g.bench_function("crba", |b| {
        b.iter(|| {
            let i = next();
            black_box(dynamics::crba(&model, &mut data, &qs[i])[(0, 0)])
        })
    });
    g.bench_function("frame_jacobian", |b| {
        b.iter(|| {
            let i = next();
            dynamics::frame_jacobian(&model, &mut data, &qs[i], ee, ReferenceFrame::LocalWorldAligned);
            black_box(data.jacobian[(0, 0)])
        })
    });
    g.bench_function("lambda_linear", |b| {
        b.iter(|| {
            let i = next();
            let r = dynamics::operational_space_inertia(&model, &mut data, &qs[i], ee, block, 0.0);
            black_box((r.is_ok(), data.lambda[(0, 0)]))
        })
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    for name in ["panda", "ur5", "puma560", "planar2r"] {
        bench_robot(c, name);
    }
}

criterion_group! {
    name = dynamics_benches;
    config = Criterion::default().sample_size(50).warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = benches
}
criterion_main!(dynamics_benches);
