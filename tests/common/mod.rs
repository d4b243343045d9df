//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

use torqueloop::model::Model;

/// Path of a file relative to the repository root.
pub fn repo_path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// One of the shipped robots from `configs/robots/<name>.toml`.
pub fn robot(name: &str) -> Model {
    let path = repo_path(&format!("configs/robots/{name}.toml"));
    torqueloop::model::robot_file::load_model(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// The four shipped robots.
pub const ROBOTS: [&str; 4] = ["planar2r", "puma560", "panda", "ur5"];

/// A deterministic pseudo-random vector in `[lo, hi)` (splitmix64), so test
/// inputs need no RNG crate and are the same on every run.
pub fn pseudo_random(seed: u64, n: usize, lo: f64, hi: f64) -> Vec<f64> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            lo + (hi - lo) * (z >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect()
}

/// The reference README's normwise comparison: returns `(index, error,
/// scale)` of the largest `|got − want|` (NaN counts as infinite) with
/// `scale = max(1, max|want|)`; the check is `error ≤ tol · scale`.
pub fn normwise_error(got: &[f64], want: &[f64]) -> (usize, f64, f64) {
    let scale = want.iter().fold(1.0f64, |s, x| s.max(x.abs()));
    let (mut worst, mut err) = (0, 0.0f64);
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        let e = (g - w).abs();
        if e.is_nan() || e > err {
            (worst, err) = (k, if e.is_nan() { f64::INFINITY } else { e });
        }
    }
    (worst, err, scale)
}
