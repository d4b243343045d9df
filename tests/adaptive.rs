//! The Slotine–Li adaptive law (`law = "adaptive"`) in closed loop with the
//! plant, in process (lockstep semantics: the torque answering state k acts
//! over [t_k, t_k+1]).
//!
//! * Planar RR arm with an unknown 1 kg tip load
//!   (`configs/planar2r_payload_adaptive.toml`): the tracking error ends
//!   below 1e-3 rad and the estimated load mass within 5 % of the truth; the
//!   Lyapunov function `V = ½ sᵀ M s + ½ ãᵀ Γ⁻¹ ã` (Slotine & Li 1987, eq.
//!   (11); `M` the plant's, `ã` against the plant's parameters) does not
//!   increase beyond integration error — its per-step increases are
//!   second-order effects of the held torque and the Euler-integrated
//!   adaptation, so they shrink when the step is halved.
//! * With `Γ = 0` the law is the fixed-model Slotine–Li law
//!   `τ = M q̈_r + C q̇_r + g − K_D s`, built here from CRBA, the Christoffel
//!   Coriolis matrix and gravity: same torques to 1e-12.
//! * Panda with its 2 kg payload unknown: the joint RMS error over the last
//!   second is at least 5× below computed torque with the same wrong model
//!   (`configs/panda_payload_mismatch.toml`).
//! * Bad configs name file, line and key.

use nalgebra::DVector;
use torqueloop::config::{ClockMode, ConfigError, Experiment, Overrides};
use torqueloop::control::{Adaptive, ControlOutput, Controller, ControllerConfig};
use torqueloop::dynamics::{Data, RegressorData, coriolis_matrix, crba, gravity};
use torqueloop::process::run_lockstep_in_process;
use torqueloop::sim::Plant;

mod common;

fn experiment(file: &str, over: Overrides) -> Experiment {
    let path = common::repo_path("configs").join(file);
    let over = Overrides {
        clock: Some(ClockMode::Lockstep),
        ..over
    };
    Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"))
}

fn adaptive(exp: &Experiment) -> Adaptive {
    let ControllerConfig::Adaptive(cfg) = &exp.controller else {
        panic!("{}: not an adaptive law", exp.path.display());
    };
    let reference = exp.reference().unwrap_or_else(|e| panic!("{e}"));
    Adaptive::new(exp.controller_model.clone(), reference, cfg).unwrap_or_else(|e| panic!("{e}"))
}

/// One closed-loop run with the law's internals visible.
struct Run {
    /// `V_k` at every tick.
    v: Vec<f64>,
    /// `h · s_kᵀ K_D s_k`: the dissipation over step k (continuous time).
    dissipation: Vec<f64>,
    /// `max_i |q_d − q|` at every tick.
    error: Vec<f64>,
    estimate: Vec<f64>,
    initial: Vec<f64>,
    truth: Vec<f64>,
    h: f64,
}

fn run(exp: &Experiment, kd: f64) -> Run {
    let mut law = adaptive(exp);
    let n = exp.plant_model.dof();
    let mut plant = Plant::new(exp.plant_model.clone(), exp.plant, &exp.q0);
    let mut data = Data::new(&exp.plant_model);
    let mut out = ControlOutput::new(n);
    let h = exp.period();
    let truth: Vec<f64> = law
        .estimated_bodies()
        .iter()
        .flat_map(|&b| exp.plant_model.bodies[b].to_parameters())
        .collect();
    let gamma = law.gamma().to_vec();
    let mut r = Run {
        v: Vec::new(),
        dissipation: Vec::new(),
        error: Vec::new(),
        estimate: Vec::new(),
        initial: law.initial_estimate().to_vec(),
        truth: truth.clone(),
        h,
    };
    for _ in 0..exp.ticks {
        let q: Vec<f64> = plant.q.iter().copied().collect();
        let qd: Vec<f64> = plant.qd.iter().copied().collect();
        let a_k = law.estimate().to_vec();
        law.compute(plant.t, &q, &qd, &mut out);
        let s = DVector::from_column_slice(law.sliding());
        let m = crba(&exp.plant_model, &mut data, &q);
        let kinetic = 0.5 * s.dot(&(m * &s));
        let param: f64 = a_k
            .iter()
            .zip(&truth)
            .zip(&gamma)
            .filter(|(_, g)| **g > 0.0)
            .map(|((a, p), g)| 0.5 * (a - p) * (a - p) / g)
            .sum();
        r.v.push(kinetic + param);
        r.dissipation.push(h * kd * s.norm_squared());
        r.error.push(
            q.iter()
                .zip(out.q_d.iter())
                .map(|(q, d)| (q - d).abs())
                .fold(0.0, f64::max),
        );
        plant.step(out.tau.as_slice(), h);
    }
    r.estimate = law.estimate().to_vec();
    r
}

/// Largest `V_{k+1} − V_k + dissipation_k` over the run, relative to `V_0`:
/// zero for the continuous-time law, integration error here.
fn worst_excess(r: &Run) -> f64 {
    r.v.windows(2)
        .zip(&r.dissipation)
        .map(|(w, d)| w[1] - w[0] + d)
        .fold(f64::NEG_INFINITY, f64::max)
        / r.v[0]
}

#[test]
fn planar_arm_tracks_and_identifies_an_unknown_load() {
    let exp = experiment("planar2r_payload_adaptive.toml", Overrides::default());
    let ControllerConfig::Adaptive(cfg) = &exp.controller else {
        unreachable!()
    };
    assert_eq!(cfg.kd.len(), 1, "the V bookkeeping below assumes one K_D");
    let r = run(&exp, cfg.kd[0]);
    let load = exp
        .payload
        .as_ref()
        .expect("the experiment has a payload")
        .mass;
    let link = r.initial[0];
    let mass = r.estimate[0] - link;
    let last_second = (1.0 / r.h).round() as usize;
    let final_error = r.error[r.error.len() - last_second..]
        .iter()
        .fold(0.0f64, |a, b| a.max(*b));
    let diag = format!(
        "load mass estimate {mass} (truth {load}), final error {final_error:e} rad, \
         estimate {:?}, truth {:?}, V {:e} → {:e}",
        r.estimate,
        r.truth,
        r.v[0],
        r.v[r.v.len() - 1]
    );
    eprintln!("{diag}");
    assert!(
        final_error < 1e-3,
        "tracking error over the last second: {diag}"
    );
    assert!(
        (mass - load).abs() < 0.05 * load,
        "load mass not within 5 %: {diag}"
    );
    // Planar motion cannot excite I_xx, I_xy, I_yy, I_xz, I_yz, m c_z (their
    // regressor columns vanish), so their errors stay in V: the load's
    // I_yy error alone is 14 % of V_0 here. The excited part must go.
    assert!(r.v[r.v.len() - 1] < 0.2 * r.v[0], "V did not decay: {diag}");

    // V non-increasing up to integration error, which halving h shrinks
    let excess = worst_excess(&r);
    let fine = experiment(
        "planar2r_payload_adaptive.toml",
        Overrides {
            rate_hz: Some(2.0 * exp.rate_hz),
            ..Overrides::default()
        },
    );
    let excess_fine = worst_excess(&run(&fine, cfg.kd[0]));
    eprintln!("V excess per step / V0: {excess:e} at h, {excess_fine:e} at h/2");
    // Measured: 1.4e-4 · V_0 at 1 kHz, 3.6e-5 · V_0 at 2 kHz — second order
    // in h, as the held torque and the Euler step of â predict. The bound
    // asserted: at most 1e-3 · V_0 per step, shrinking at least 3× (≈ 4×
    // for O(h²)) when h is halved.
    assert!(
        excess < 1e-3,
        "V rose by {excess:e}·V0 in one step beyond the dissipation"
    );
    assert!(
        excess_fine < excess / 3.0,
        "V's excess does not shrink like h²: {excess:e} → {excess_fine:e}"
    );
}

/// The recorded planar run, analysed: `analyze`'s `parameter_estimates`
/// has the plant's values, the controller's initial estimate and the
/// load's mass at the end; the Lyapunov function in the log starts at the
/// value computed here from the law's internals and the plant's CRBA, and
/// never increases beyond integration error.
#[test]
fn the_recorded_planar_run_shows_the_estimates_converge_and_v_decrease() {
    use torqueloop::analysis::{AnalyzeOptions, analyze_file, plots, report};
    let exp = experiment("planar2r_payload_adaptive.toml", Overrides::default());
    let dir = std::env::temp_dir().join(format!("torqueloop-adaptive-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("planar2r_payload_adaptive.mcap");
    let (_, stats) =
        torqueloop::process::recorder::record_lockstep_in_process(&exp, &log, 0.0).unwrap();
    assert_eq!(stats.estimate.records, exp.ticks + 1);
    assert_eq!(stats.dropped(), 0);
    let opts = AnalyzeOptions {
        collect_plots: true,
        ..AnalyzeOptions::default()
    };
    let a = analyze_file(&log, &opts, &mut |_, _| {}).unwrap_or_else(|e| panic!("{e}"));
    let p = a.parameter_estimates.as_ref().expect("parameter_estimates");
    let body = 1; // the second link carries the end effector
    let truth = exp.plant_model.bodies[body].to_parameters();
    let initial = exp.controller_model.bodies[body].to_parameters();
    assert_eq!(p.names.len(), 10);
    assert_eq!(p.names[0], "joint2.m");
    for k in 0..10 {
        assert_eq!(p.truth[k], Some(truth[k]), "{}", p.names[k]);
        assert_eq!(p.initial[k], Some(initial[k]), "{}", p.names[k]);
    }
    assert_eq!(p.samples, exp.ticks + 1);
    let load = exp.payload.as_ref().unwrap().mass;
    let mass = p.last[0] - initial[0];
    assert!(
        (mass - load).abs() < 0.05 * load,
        "load mass {mass} vs {load}"
    );
    // V_0 from the law's internals at state 0 and the plant's model
    let mut law = adaptive(&exp);
    let mut plant = Plant::new(exp.plant_model.clone(), exp.plant, &exp.q0);
    let q: Vec<f64> = plant.q.iter().copied().collect();
    let qd: Vec<f64> = plant.qd.iter().copied().collect();
    let mut out = ControlOutput::new(2);
    law.compute(plant.t, &q, &qd, &mut out);
    plant.step(out.tau.as_slice(), exp.period());
    let s = DVector::from_column_slice(law.sliding());
    let m = crba(&exp.plant_model, &mut Data::new(&exp.plant_model), &q).clone();
    let gamma = law.gamma();
    let v0 = 0.5 * s.dot(&(m * &s))
        + (0..10)
            .filter(|&k| gamma[k] > 0.0)
            .map(|k| 0.5 * (initial[k] - truth[k]).powi(2) / gamma[k])
            .sum::<f64>();
    let v = p.lyapunov.as_ref().expect("V in the log");
    eprintln!("V in the log: {v:?}, V_0 here {v0:e}");
    assert!(
        (v.initial - v0).abs() <= 1e-12 * v0,
        "V_0 {} vs {v0}",
        v.initial
    );
    assert_eq!(v.samples, exp.ticks + 1);
    // Not increasing beyond integration error: per tick at most 1e-3·V_0
    // (tests/adaptive.rs measures the excess over the dissipation at
    // 1.4e-4·V_0), and never more than 1e-3·V_0 above its running minimum.
    assert!(
        v.max_step_increase <= 1e-3 * v.initial,
        "V rose by {:e} in one tick (V_0 {:e})",
        v.max_step_increase,
        v.initial
    );
    assert!(
        v.max_rise <= 1e-3 * v.initial,
        "V climbed {:e} above its running minimum at t = {} s (V_0 {:e})",
        v.max_rise,
        v.max_rise_time_s,
        v.initial
    );
    assert!(v.last < 0.2 * v.initial, "V {:e} → {:e}", v.initial, v.last);
    // analyze --json and the plots
    let j = report::json(&a);
    assert_eq!(j["parameter_estimates"]["names"][0], "joint2.m");
    assert_eq!(j["parameter_estimates"]["true"][0], truth[0]);
    assert_eq!(j["parameter_estimates"]["initial"][0], initial[0]);
    assert_eq!(j["parameter_estimates"]["final"][0], p.last[0]);
    let files = plots::write_all(&a, &dir, "planar").unwrap();
    for fig in ["planar_parameter_estimates.png", "planar_lyapunov.png"] {
        let f = files
            .iter()
            .find(|f| f.path.ends_with(fig))
            .unwrap_or_else(|| panic!("{fig} not written: {files:?}"));
        assert!(f.ink > 0.01, "{fig}: {} of the pixels drawn", f.ink);
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn planar_computed_torque_with_the_wrong_model_is_worse() {
    // The same run with computed torque on the model without the load: the
    // load's weight is an unmodelled disturbance, a steady tracking error.
    let ct = experiment(
        "planar2r_payload_computed_torque.toml",
        Overrides::default(),
    );
    let ad = experiment("planar2r_payload_adaptive.toml", Overrides::default());
    let skip = ct.duration - 1.0;
    let s_ct = run_lockstep_in_process(&ct, skip).unwrap_or_else(|e| panic!("{e}"));
    let s_ad = run_lockstep_in_process(&ad, skip).unwrap_or_else(|e| panic!("{e}"));
    let worst = |v: &[f64]| v.iter().fold(0.0f64, |a, b| a.max(*b));
    let (e_ct, e_ad) = (
        worst(&s_ct.joint_max_error_rad),
        worst(&s_ad.joint_max_error_rad),
    );
    eprintln!("last second, max joint error: computed torque {e_ct:e}, adaptive {e_ad:e}");
    assert!(e_ad < 1e-3, "adaptive {e_ad:e}");
    assert!(
        e_ct > 10.0 * e_ad,
        "computed torque {e_ct:e}, adaptive {e_ad:e}"
    );
    assert_eq!(s_ad.controller, "adaptive");
    assert_eq!(s_ad.saturated_ticks, 0);
}

#[test]
fn frozen_adaptation_is_the_fixed_model_law() {
    let text = std::fs::read_to_string(common::repo_path("configs/planar2r_payload_adaptive.toml"))
        .expect("config");
    let text = text
        .lines()
        .map(|l| {
            if l.starts_with("gamma") {
                "gamma = 0.0"
            } else {
                l
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let path = common::repo_path("configs/planar2r_payload_adaptive.toml");
    let exp =
        Experiment::from_str(&text, &path, &Overrides::default()).unwrap_or_else(|e| panic!("{e}"));
    let ControllerConfig::Adaptive(cfg) = &exp.controller else {
        unreachable!()
    };
    let mut law = adaptive(&exp);
    let m = exp.controller_model.clone();
    let n = m.dof();
    let (mut d, mut rd) = (Data::new(&m), RegressorData::new(&m));
    let mut out = ControlOutput::new(n);
    let lambda = cfg.lambda[0];
    let kd = cfg.kd[0];
    let initial = law.estimate().to_vec();
    let torqueloop::control::Reference::Joint(traj) = exp.reference().unwrap() else {
        unreachable!()
    };
    for k in 0..200u64 {
        // states around the reference (errors up to 0.1 rad, 0.5 rad/s),
        // so that no torque reaches the 100 N·m effort limit
        let t = k as f64 * 1e-2;
        let mut r = torqueloop::trajectory::JointReference::zeros(n);
        traj.sample(t, &mut r);
        let q: Vec<f64> = common::pseudo_random(3 * k, n, -0.1, 0.1)
            .iter()
            .zip(r.q.iter())
            .map(|(e, q)| q + e)
            .collect();
        let qd: Vec<f64> = common::pseudo_random(3 * k + 1, n, -0.5, 0.5)
            .iter()
            .zip(r.qd.iter())
            .map(|(e, v)| v + e)
            .collect();
        law.compute(t, &q, &qd, &mut out);
        assert_eq!(out.flags, 0, "tick {k}: flags {:#x}", out.flags);
        assert_eq!(r.q.as_slice(), out.q_d.as_slice());
        let e = DVector::from_column_slice(&q) - &r.q;
        let ed = DVector::from_column_slice(&qd) - &r.qd;
        let qd_r = &r.qd - &e * lambda;
        let qdd_r = &r.qdd - &ed * lambda;
        let s = &ed + &e * lambda;
        let mm = crba(&m, &mut d, &q).clone();
        let g = gravity(&m, &mut d, &q).clone();
        let c = coriolis_matrix(&m, &mut rd, &q, &qd);
        let want = mm * qdd_r + c * qd_r + g - s * kd;
        let err = (&out.tau - &want).amax();
        assert!(
            err < 1e-12 * want.amax().max(1.0),
            "tick {k}: |Δτ| = {err:e}, τ = {want}"
        );
    }
    assert_eq!(
        law.estimate(),
        initial.as_slice(),
        "Γ = 0 keeps the estimate"
    );
}

#[test]
fn panda_adaptive_beats_computed_torque_with_the_same_unknown_payload() {
    let ct = experiment("panda_payload_mismatch.toml", Overrides::default());
    let ad = experiment("panda_payload_adaptive.toml", Overrides::default());
    assert_eq!(ct.duration, ad.duration, "same run length");
    assert_eq!(ct.plant_model, ad.plant_model, "same plant");
    assert_eq!(ct.controller_model, ad.controller_model, "same wrong model");
    let skip = ct.duration - 1.0;
    let rms = |s: &torqueloop::process::Summary| {
        let v = &s.joint_rms_error_rad;
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    };
    let s_ct = run_lockstep_in_process(&ct, skip).unwrap_or_else(|e| panic!("{e}"));
    let s_ad = run_lockstep_in_process(&ad, skip).unwrap_or_else(|e| panic!("{e}"));
    let (r_ct, r_ad) = (rms(&s_ct), rms(&s_ad));
    eprintln!("Panda, last second, joint RMS error: computed torque {r_ct:e}, adaptive {r_ad:e}");
    assert!(
        r_ad * 5.0 <= r_ct,
        "adaptive {r_ad:e} is not 5× below computed torque {r_ct:e}"
    );
    assert_eq!(s_ad.saturated_ticks, 0);
    assert_eq!(s_ad.controller_guard_ticks, 0);
}

fn load_err(text: &str) -> String {
    let path = common::repo_path("configs/bad_adaptive.toml");
    match Experiment::from_str(text, &path, &Overrides::default()) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e @ ConfigError::Invalid { .. }) => e.to_string(),
        Err(e) => panic!("wrong error kind: {e}"),
    }
}

fn planar_text(controller: &str) -> String {
    let robot = common::repo_path("configs/robots/planar2r.toml");
    format!(
        "[experiment]\nname = \"bad\"\nrobot = \"{}\"\nduration = 1.0\nclock = \"lockstep\"\n\n\
         [controller]\nlaw = \"adaptive\"\n{controller}\n\n[trajectory.joint]\ntype = \"hold\"\n",
        robot.display()
    )
}

#[test]
fn bad_adaptive_configs_name_file_line_and_key() {
    let cases = [
        (
            "lambda = 10\nkd = 10\ngamma = 1\nadapt = [\"joint1\", \"elbow\"]",
            12,
            "no joint `elbow`",
        ),
        (
            "lambda = 10\nkd = 10\ngamma = 1\nadapt = \"everything\"",
            12,
            "unknown set",
        ),
        (
            "lambda = 10\nkd = 10\ngamma = [1, -2, 1, 1, 1, 1, 1, 1, 1, 1]",
            11,
            "gamma[1] = -2",
        ),
        (
            "lambda = 10\nkd = 10\ngamma = [1, 2, 3]",
            11,
            "has 3 entries",
        ),
        ("lambda = 10\nkd = -1\ngamma = 1", 10, "kd[0] = -1"),
        (
            "lambda = 10\nkd = 10\ngamma = 1\nlower = 0.5",
            12,
            "outside [0.5, inf]",
        ),
    ];
    for (controller, line, what) in cases {
        let e = load_err(&planar_text(controller));
        let at = format!("bad_adaptive.toml:{line}: controller:");
        assert!(e.contains(&at), "expected `{at}` in: {e}");
        assert!(e.contains(what), "expected `{what}` in: {e}");
    }
    // an unknown key of the law
    let e = load_err(&planar_text("lambda = 10\nkd = 10\ngamma = 1\nwhat = 1"));
    assert!(
        e.contains("bad_adaptive.toml:") && e.contains("what"),
        "{e}"
    );
}
