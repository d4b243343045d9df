//! Lockstep closed-loop tests of the shipped experiments, plant and
//! controller chained in-process (`process::run_lockstep_in_process`, the
//! same ticks as a lockstep run over IPC).

mod common;

use torqueloop::config::{ClockMode, Experiment, Overrides};
use torqueloop::process::{Summary, run_lockstep_in_process};

fn run(file: &str, skip: f64) -> Summary {
    let path = common::repo_path(&format!("configs/{file}"));
    let over = Overrides {
        clock: Some(ClockMode::Lockstep),
        ..Default::default()
    };
    let exp = Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"));
    let s = run_lockstep_in_process(&exp, skip).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.ticks, exp.ticks);
    assert_eq!(s.missed_commands, 0);
    assert_eq!(s.non_finite_commands, 0);
    assert_eq!(s.controller_guard_ticks, 0, "{s:?}");
    assert!(
        s.final_q
            .iter()
            .chain(&s.joint_max_error_rad)
            .all(|v| v.is_finite()),
        "{s:?}"
    );
    s
}

/// Largest entry; NaN if any entry is NaN (so a diverged run cannot pass).
fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(0.0, |a, b| {
        if a.is_nan() || b.is_nan() {
            f64::NAN
        } else {
            a.max(b)
        }
    })
}

#[test]
fn computed_torque_with_the_exact_model_stays_below_a_microradian() {
    let s = run("planar2r_quintic_computed_torque.toml", 0.2);
    assert!(max(&s.joint_max_error_rad) < 1e-6, "{s:?}");
}

#[test]
fn computed_torque_draws_the_lecture_circle() {
    // Cubic time scaling: the reference acceleration jumps at both ends, so
    // the error is bounded rather than vanishing (Kp = 400 1/s²).
    let s = run("planar2r_circle_computed_torque.toml", 0.0);
    assert!(max(&s.joint_max_error_rad) < 1e-4, "{s:?}");
    assert!(s.cartesian_max_error_m.unwrap() < 1e-4, "{s:?}");
}

#[test]
fn opspace_keeps_the_panda_circle_below_a_millimetre() {
    let s = run("panda_opspace_circle.toml", 0.0);
    let rms = s.cartesian_rms_error_m.unwrap();
    assert!(rms < 1e-3, "Cartesian RMS {rms} m");
}

#[test]
fn pd_gravity_converges_to_the_joint_goal() {
    let s = run("puma560_pd_gravity.toml", 3.0);
    assert!(
        max(&s
            .joint_final_error_rad
            .iter()
            .map(|e| e.abs())
            .collect::<Vec<_>>())
            < 1e-3,
        "{s:?}"
    );
}

#[test]
fn cartesian_pd_moves_the_ur5_tool_along_the_line() {
    let s = run("ur5_cartesian_pd.toml", 3.0);
    assert!(s.cartesian_max_error_m.unwrap() < 5e-3, "{s:?}");
}

#[test]
fn an_unknown_payload_bounds_but_increases_the_error() {
    let exact = run("panda_joint_ct_exact.toml", 1.0);
    let wrong = run("panda_payload_mismatch.toml", 1.0);
    let (e, w) = (
        max(&exact.joint_max_error_rad),
        max(&wrong.joint_max_error_rad),
    );
    assert!(
        w > 10.0 * e && w < 0.1,
        "mismatched model error {w} (exact {e})"
    );
}

#[test]
fn lockstep_runs_are_bit_identical() {
    let a = run("panda_payload_mismatch.toml", 0.0);
    let b = run("panda_payload_mismatch.toml", 0.0);
    assert_eq!(a, b);
    assert!(
        a.final_q
            .iter()
            .zip(&b.final_q)
            .all(|(x, y)| x.to_bits() == y.to_bits())
    );
}
