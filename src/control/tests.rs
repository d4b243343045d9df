//! Closed-loop tests of the control laws on the shipped robots: an RK4
//! plant (ABA on the exact model, no friction) with the controller's torque
//! held constant over each 1 ms step. (Closed loops with the full plant,
//! friction included, are in `tests/closed_loop.rs`.)

use std::path::Path;

use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector3};

use super::*;
use crate::dynamics::ik::rotation_log;
use crate::dynamics::{Data, aba, crba, forward_kinematics};
use crate::model::Model;
use crate::model::robot_file::load_model;
use crate::sim::{Integrator, IntegratorWorkspace};
use crate::trajectory::{
    CartesianTrajectory, CartesianTrajectoryConfig, JointTrajectory, Sinusoid, TimeScaling,
};

const H: f64 = 1e-3;

/// A shipped robot without friction: the test plant has none, so this is
/// the exact model (friction compensation is tested separately).
fn robot(name: &str) -> Model {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("configs/robots/{name}.toml"));
    load_model(&path)
        .unwrap_or_else(|e| panic!("{e}"))
        .without_friction()
}

fn ee_pose(model: &Model, q: &[f64]) -> Isometry3<f64> {
    let mut d = Data::new(model);
    forward_kinematics(model, &mut d, q);
    let x = d.o_m_f[model.ee_frame];
    Isometry3::from_parts(
        Translation3::from(x.trans),
        UnitQuaternion::from_matrix(&x.rot),
    )
}

/// Runs the closed loop from `(q0, 0)` for `t_end` seconds; `observe` sees
/// every tick's time, state and output (before the step).
fn simulate(
    plant: &Model,
    ctrl: &mut dyn Controller,
    q0: &[f64],
    t_end: f64,
    mut observe: impl FnMut(f64, &[f64], &[f64], &ControlOutput),
) -> (Vec<f64>, Vec<f64>) {
    let n = plant.dof();
    let mut data = Data::new(plant);
    let mut ws = IntegratorWorkspace::new(n);
    let mut out = ControlOutput::new(n);
    let mut q = q0.to_vec();
    let mut qd = vec![0.0; n];
    let steps = (t_end / H).round() as usize;
    for k in 0..steps {
        let t = k as f64 * H;
        ctrl.compute(t, &q, &qd, &mut out);
        assert!(out.tau.iter().all(|v| v.is_finite()));
        observe(t, &q, &qd, &out);
        let tau = out.tau.as_slice();
        Integrator::Rk4.step(&mut q, &mut qd, H, &mut ws, |q, qd, acc| {
            acc.copy_from_slice(aba(plant, &mut data, q, qd, tau).as_slice());
        });
    }
    (q, qd)
}

/// `max_i |a_i − b_i|`.
fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn parse(src: &str) -> ControllerConfig {
    toml::from_str(src).unwrap_or_else(|e| panic!("{e}"))
}

fn build(src: &str, model: &Model, reference: Reference) -> Box<dyn Controller> {
    build_controller(&parse(src), model.clone(), reference).unwrap_or_else(|e| panic!("{e}"))
}

fn sinusoid(center: &[f64], amplitude: f64, hz: f64, ramp: f64) -> JointTrajectory {
    let n = center.len();
    let phase = DVector::from_fn(n, |i, _| 0.7 * i as f64);
    let freq = DVector::from_fn(n, |i, _| hz * (1.0 + 0.15 * i as f64));
    JointTrajectory::Sinusoid(
        Sinusoid::new(
            DVector::from_column_slice(center),
            DVector::from_element(n, amplitude),
            freq,
            phase,
            Some(TimeScaling::quintic(ramp).unwrap()),
        )
        .unwrap(),
    )
}

const PANDA_READY: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
const UR5_HOME: [f64; 6] = [0.3, -1.2, 1.5, -1.9, -1.57, 0.2];

#[test]
fn computed_torque_with_the_exact_model_tracks_joint_trajectories() {
    // Start 0.5 mrad off the reference; after the transient (ωn = 200 rad/s,
    // critically damped, ωn·h = 0.2) the only error source is the 1 ms
    // torque hold, a lag of order (h/2)·(d/dt of the torque)/Kp, which the
    // stiff exact-model loop keeps below 1e-6 rad.
    let cfg = "law = \"computed_torque\"\nkp = 40000";
    let cases: [(&str, Vec<f64>, JointTrajectory); 2] = [
        (
            "planar2r",
            vec![0.2, 0.6],
            JointTrajectory::quintic(
                &[0.0, 2.0],
                &[
                    DVector::from_column_slice(&[0.2, 0.6]),
                    DVector::from_column_slice(&[0.7, 0.1]),
                ],
            )
            .unwrap(),
        ),
        (
            "panda",
            PANDA_READY.to_vec(),
            sinusoid(&PANDA_READY, 0.1, 0.4, 1.0),
        ),
    ];
    for (name, q_ref0, traj) in cases {
        let model = robot(name);
        let mut ctrl = build(cfg, &model, Reference::Joint(traj));
        assert_eq!(ctrl.name(), "computed_torque");
        let q0: Vec<f64> = q_ref0.iter().map(|q| q + 5e-4).collect();
        let mut worst: f64 = 0.0;
        simulate(&model, ctrl.as_mut(), &q0, 2.0, |t, q, _, out| {
            assert_eq!(
                out.flags & !SINGULAR,
                0,
                "{name}: flags {:#x} at {t}",
                out.flags
            );
            assert!(!out.has_x_d);
            if t > 0.25 {
                worst = worst.max(max_diff(out.q_d.as_slice(), q));
            }
        });
        eprintln!("{name}: computed torque max joint error after 0.25 s {worst:.3e} rad");
        assert!(worst < 1e-6, "{name}: max joint error {worst:.3e} rad");
    }
}

#[test]
fn pd_gravity_converges_to_a_joint_goal_on_the_puma() {
    let model = robot("puma560");
    let goal = [0.3, -0.5, 0.4, 0.2, 0.5, -0.3];
    let q0 = [0.0, -0.2, 0.1, -0.3, 0.9, 0.2];
    // Gains scaled by the joint inertia (the wrist's is ~1e-4 kg m², too
    // small for uniform gains at 1 kHz): ω = 10 rad/s per joint.
    let mut d = Data::new(&model);
    let m = crba(&model, &mut d, &goal).clone();
    let w: f64 = 10.0;
    let kp: Vec<f64> = (0..6).map(|i| w * w * m[(i, i)]).collect();
    let kd: Vec<f64> = (0..6).map(|i| 2.0 * w * m[(i, i)]).collect();
    let cfg = ControllerConfig::PdGravity(JointLawConfig {
        kd: Some(kd),
        ..JointLawConfig::new(kp)
    });
    let reference =
        Reference::Joint(JointTrajectory::hold(DVector::from_column_slice(&goal)).unwrap());
    let mut ctrl = build_controller(&cfg, model.clone(), reference).unwrap();
    let (q, qd) = simulate(&model, ctrl.as_mut(), &q0, 3.0, |_, _, _, out| {
        assert_eq!(out.flags & (NONFINITE_GUARD | SATURATED), 0);
    });
    let err = q
        .iter()
        .zip(goal)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let speed = qd.iter().map(|v| v.abs()).fold(0.0, f64::max);
    eprintln!("puma560 PD+g: final error {err:.3e} rad, speed {speed:.3e} rad/s");
    assert!(
        err < 1e-4 && speed < 1e-3,
        "error {err:.3e} rad, speed {speed:.3e} rad/s"
    );
}

#[test]
fn opspace_tracks_a_circle_with_the_panda() {
    let model = robot("panda");
    let start = ee_pose(&model, &PANDA_READY);
    let traj = CartesianTrajectoryConfig::Circle {
        radius: Some(0.15),
        center_offset: None,
        normal: [0.0, 0.0, 1.0],
        duration: 2.0,
        revolutions: 1.0,
        profile: crate::trajectory::Profile::Quintic,
        start_time: 0.0,
    }
    .build(&start)
    .unwrap();
    let mut ctrl = build(
        "law = \"opspace\"\nkp = 400",
        &model,
        Reference::Cartesian(traj),
    );
    let (mut sq, mut count, mut worst_rot): (f64, usize, f64) = (0.0, 0, 0.0);
    let mut d = Data::new(&model);
    let (q, _) = simulate(&model, ctrl.as_mut(), &PANDA_READY, 2.0, |_, q, _, out| {
        assert_eq!(out.flags, 0);
        let (p_d, r_d) = out.x_d().unwrap();
        forward_kinematics(&model, &mut d, q);
        let x = d.o_m_f[model.ee_frame];
        sq += (p_d - x.trans).norm_squared();
        count += 1;
        let r_err = rotation_log(&(*r_d.to_rotation_matrix().matrix() * x.rot.transpose()));
        worst_rot = worst_rot.max(r_err.norm());
        assert!(out.manipulability > 0.01);
        for (j, qj) in model.joints.iter().zip(q) {
            assert!(
                (j.limits.lower..=j.limits.upper).contains(qj),
                "{} = {qj}",
                j.name
            );
        }
    });
    let rms = (sq / count as f64).sqrt();
    // the null-space posture keeps the elbow near the start
    let drift = q
        .iter()
        .zip(PANDA_READY)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "panda opspace circle: RMS {rms:.3e} m, worst rotation {worst_rot:.3e} rad, joint drift {drift:.3}"
    );
    assert!(rms < 1e-3, "RMS Cartesian error {rms:.3e} m");
    assert!(worst_rot < 1e-2, "orientation error {worst_rot:.3e} rad");
}

#[test]
fn cartesian_pd_with_gravity_converges_on_the_ur5() {
    let model = robot("ur5");
    let start = ee_pose(&model, &UR5_HOME);
    let traj = CartesianTrajectoryConfig::Line {
        end: None,
        offset: Some([0.05, -0.04, 0.06]),
        duration: 1.0,
        profile: crate::trajectory::Profile::Quintic,
        start_time: 0.0,
    }
    .build(&start)
    .unwrap();
    let goal = start.translation.vector + Vector3::new(0.05, -0.04, 0.06);
    let src =
        "law = \"cartesian_pd\"\nkp = 2000\nkd = 150\norientation_kp = 100\norientation_kd = 6";
    let mut ctrl = build(src, &model, Reference::Cartesian(traj));
    let (q, qd) = simulate(&model, ctrl.as_mut(), &UR5_HOME, 3.0, |_, _, _, out| {
        assert_eq!(out.flags & (NONFINITE_GUARD | SATURATED), 0);
    });
    let x = ee_pose(&model, &q);
    let perr = (x.translation.vector - goal).norm();
    let rerr = x.rotation.angle_to(&start.rotation);
    let speed = qd.iter().map(|v| v.abs()).fold(0.0, f64::max);
    eprintln!("ur5 Cartesian PD+g: final position error {perr:.3e} m, orientation {rerr:.3e} rad");
    assert!(
        perr < 1e-3 && rerr < 1e-3 && speed < 1e-2,
        "{perr:.3e} m, {rerr:.3e} rad, {speed:.3e} rad/s"
    );
}

#[test]
fn joint_laws_follow_a_cartesian_reference_through_ik() {
    // Computed torque on the planar arm, reference given in Cartesian space.
    let model = robot("planar2r");
    let q0 = [0.3, 1.1];
    let start = ee_pose(&model, &q0);
    let traj = CartesianTrajectoryConfig::Line {
        end: None,
        offset: Some([-0.15, 0.1, 0.0]),
        duration: 1.0,
        profile: crate::trajectory::Profile::Quintic,
        start_time: 0.0,
    }
    .build(&start)
    .unwrap();
    let mut ctrl = build(
        "law = \"computed_torque\"\nkp = 2500",
        &model,
        Reference::Cartesian(traj.clone()),
    );
    let mut worst: f64 = 0.0;
    let mut d = Data::new(&model);
    simulate(&model, ctrl.as_mut(), &q0, 1.2, |_, q, _, out| {
        assert_eq!(out.flags, 0, "flags {:#x}", out.flags);
        let (p_d, _) = out.x_d().unwrap();
        forward_kinematics(&model, &mut d, q);
        worst = worst.max((d.o_m_f[model.ee_frame].trans - p_d).norm());
    });
    eprintln!("planar2r computed torque via IK: worst Cartesian error {worst:.3e} m");
    assert!(worst < 1e-4, "{worst:.3e} m");

    // an unreachable target: IK_FAILED, but the torque stays finite
    let far = CartesianTrajectory::hold(Isometry3::translation(2.0, 0.5, 0.0)).unwrap();
    let mut ctrl = build(
        "law = \"pd_gravity\"\nkp = 100",
        &model,
        Reference::Cartesian(far),
    );
    let mut out = ControlOutput::new(2);
    ctrl.compute(0.0, &q0, &[0.0, 0.0], &mut out);
    assert!(out.has(IK_FAILED), "flags {:#x}", out.flags);
    assert!(out.tau.iter().all(|v| v.is_finite()) && out.q_d.iter().all(|v| v.is_finite()));

    // a reference that leaves the arm's plane cannot be converted
    let off = CartesianTrajectory::hold(Isometry3::translation(0.5, 0.3, 0.2)).unwrap();
    let e = build_controller(
        &parse("law = \"pd\"\nkp = 1"),
        model.clone(),
        Reference::Cartesian(off),
    )
    .err()
    .unwrap();
    assert!(
        matches!(e, ControlError::Reference { law: "pd", .. }),
        "{e}"
    );
    assert!(e.to_string().contains("x–y plane"), "{e}");

    // and a joint reference of the wrong size is rejected
    let wrong = JointTrajectory::hold(DVector::zeros(3)).unwrap();
    let e = build_controller(
        &parse("law = \"opspace\"\nkp = 1"),
        model.clone(),
        Reference::Joint(wrong),
    )
    .err()
    .unwrap();
    assert_eq!(
        e.to_string(),
        "the joint reference has 3 joints, the controller's model has 2"
    );
}

#[test]
fn opspace_with_a_joint_reference_on_a_square_arm_matches_computed_torque() {
    // UR5: square 6-D task, J⁻ᵀ path; the joint reference is converted by
    // forward kinematics, so the arm follows the joint trajectory.
    let model = robot("ur5");
    let traj = sinusoid(&UR5_HOME, 0.1, 0.5, 0.3);
    let mut ctrl = build(
        "law = \"opspace\"\nkp = 2500",
        &model,
        Reference::Joint(traj),
    );
    let mut worst: f64 = 0.0;
    simulate(&model, ctrl.as_mut(), &UR5_HOME, 1.0, |_, q, _, out| {
        assert_eq!(out.flags, 0);
        worst = worst.max(max_diff(out.q_d.as_slice(), q));
    });
    eprintln!("ur5 opspace from a joint reference: max joint error {worst:.3e} rad");
    assert!(worst < 1e-4, "{worst:.3e} rad");
}

#[test]
fn nan_input_is_guarded_for_every_law() {
    for law in [
        "pd",
        "pd_gravity",
        "computed_torque",
        "cartesian_pd",
        "opspace",
    ] {
        let model = robot("panda");
        let reference = Reference::Joint(
            JointTrajectory::hold(DVector::from_column_slice(&PANDA_READY)).unwrap(),
        );
        let mut ctrl = build(&format!("law = \"{law}\"\nkp = 100"), &model, reference);
        let mut out = ControlOutput::new(7);
        let mut q = PANDA_READY;
        q[3] = f64::NAN;
        ctrl.compute(0.0, &q, &[0.0; 7], &mut out);
        assert!(out.has(NONFINITE_GUARD), "{law}");
        assert!(out.tau.iter().all(|v| *v == 0.0), "{law}: {}", out.tau);
        let mut qd = [0.0; 7];
        qd[0] = f64::INFINITY;
        ctrl.compute(0.0, &PANDA_READY, &qd, &mut out);
        assert!(
            out.has(NONFINITE_GUARD) && out.tau.iter().all(|v| v.is_finite()),
            "{law}"
        );
        // and recovers on the next finite sample
        ctrl.compute(0.0, &PANDA_READY, &[0.0; 7], &mut out);
        assert!(!out.has(NONFINITE_GUARD), "{law}");
    }
}

#[test]
fn the_guard_falls_back_to_finite_gravity_then_zeros() {
    let effort = [10.0, 10.0, f64::INFINITY];
    let g = DVector::from_column_slice(&[1.0, -2.0, 3.0]);
    let mut flags = 0;
    let mut tau = DVector::from_column_slice(&[0.5, f64::INFINITY, 1.0]);
    sanitize_torque(&mut tau, Some(&g), &effort, &mut flags);
    assert_eq!((tau.clone(), flags), (g.clone(), NONFINITE_GUARD));
    let bad_g = DVector::from_column_slice(&[1.0, f64::NAN, 3.0]);
    let mut flags = 0;
    let mut tau = DVector::from_column_slice(&[f64::NAN, 0.0, 0.0]);
    sanitize_torque(&mut tau, Some(&bad_g), &effort, &mut flags);
    assert_eq!(
        (tau.as_slice(), flags),
        (&[0.0, 0.0, 0.0][..], NONFINITE_GUARD)
    );
    let mut flags = 0;
    let mut tau = DVector::from_column_slice(&[11.0, -30.0, 1e9]);
    sanitize_torque(&mut tau, None, &effort, &mut flags);
    assert_eq!(
        (tau.as_slice(), flags),
        (&[10.0, -10.0, 1e9][..], SATURATED)
    );
}

#[test]
fn saturation_clips_to_the_effort_limits() {
    let model = robot("panda");
    let reference = Reference::Joint(JointTrajectory::hold(DVector::from_element(7, 1.0)).unwrap());
    let mut ctrl = build("law = \"pd\"\nkp = 1e6\nkd = 0", &model, reference);
    let mut out = ControlOutput::new(7);
    let q = [0.0, 0.5, 2.0, -1.5, 0.0, 1.5, 0.0];
    ctrl.compute(0.0, &q, &[0.0; 7], &mut out);
    assert!(out.has(SATURATED));
    for (i, (joint, qi)) in model.joints.iter().zip(q).enumerate() {
        let want = (1.0 - qi).signum() * joint.limits.effort;
        assert_eq!(out.tau[i], want, "joint {i}");
    }
}

#[test]
fn gain_count_mismatch_names_the_key() {
    let model = robot("panda");
    let reference = || Reference::Joint(JointTrajectory::hold(DVector::zeros(7)).unwrap());
    let err = |src: &str| {
        build_controller(&parse(src), model.clone(), reference())
            .err()
            .unwrap()
            .to_string()
    };
    assert_eq!(
        err("law = \"pd\"\nkp = [1, 2, 3, 4, 5, 6]"),
        "controller.kp has 6 entries, the model has 7 joints"
    );
    assert_eq!(
        err("law = \"computed_torque\"\nkp = 1\nkd = [1, 2]"),
        "controller.kd has 2 entries, the model has 7 joints"
    );
    assert_eq!(
        err("law = \"opspace\"\nkp = [1, 2, 3, 4]"),
        "controller.kp has 4 entries, the task space has 6 axes"
    );
    assert_eq!(
        err("law = \"opspace\"\nkp = [1, 2, 3, 4, 5, 6]\norientation_kp = 1"),
        "controller.kp has 6 entries, the task space has 3 axes"
    );
    assert_eq!(
        err("law = \"opspace\"\nkp = 1\nkp_null = [1, 2]"),
        "controller.kp_null has 2 entries, the model has 7 joints"
    );
    assert_eq!(
        err("law = \"cartesian_pd\"\nkp = 1\nposture = [0, 0]"),
        "controller.posture has 2 entries, the model has 7 joints"
    );
    assert_eq!(
        err("law = \"pd\"\nkp = -1"),
        "controller.kp[0] = -1: gains must be finite and ≥ 0"
    );
    assert!(err("law = \"pd\"\nkp = 1\ndamping = -1").starts_with("controller.damping:"));
    let planar = robot("planar2r");
    let e = build_controller(
        &parse("law = \"opspace\"\nkp = 1\norientation = true"),
        planar,
        Reference::Joint(JointTrajectory::hold(DVector::zeros(2)).unwrap()),
    )
    .err()
    .unwrap();
    assert!(e.to_string().starts_with("controller.orientation:"), "{e}");
}

#[test]
fn default_kd_is_twice_the_square_root_of_kp() {
    let (kp, kd) = Gains::new(vec![100.0, 4.0]).resolve(2).unwrap();
    assert_eq!(
        (kp.as_slice(), kd.as_slice()),
        (&[100.0, 4.0][..], &[20.0, 4.0][..])
    );
    let (kp, kd) = Gains::uniform(9.0).resolve(3).unwrap();
    assert_eq!(
        (kp.as_slice(), kd.as_slice()),
        (&[9.0; 3][..], &[6.0; 3][..])
    );
    let (_, kd) = Gains::uniform(9.0).with_kd(vec![1.0]).resolve(2).unwrap();
    assert_eq!(kd.as_slice(), [1.0, 1.0]);
    let (kp, kd) =
        gains::task_gains(&Gains::uniform(400.0), Some(&Gains::uniform(100.0)), 6).unwrap();
    assert_eq!(kp.as_slice(), [400.0, 400.0, 400.0, 100.0, 100.0, 100.0]);
    assert_eq!(kd.as_slice(), [40.0, 40.0, 40.0, 20.0, 20.0, 20.0]);
}

#[test]
fn configs_parse_and_reject_unknown_keys() {
    let all = r#"
        law = "opspace"
        kp = [400, 400, 400]
        kd = 40
        orientation_kp = 200
        orientation_kd = [28, 28, 28]
        orientation = true
        damping = 0.02
        manipulability_threshold = 0.002
        kp_null = 10
        kd_null = 6
        posture = [0, -0.785, 0, -2.356, 0, 1.571, 0.785]
    "#;
    let ControllerConfig::Opspace(c) = parse(all) else {
        panic!()
    };
    assert_eq!(c.kp, vec![400.0; 3]);
    assert_eq!(c.kd, Some(vec![40.0]));
    assert_eq!(c.orientation, Some(true));
    assert_eq!(c.posture.as_ref().unwrap().len(), 7);
    let model = robot("panda");
    let reference =
        Reference::Joint(JointTrajectory::hold(DVector::from_column_slice(&PANDA_READY)).unwrap());
    build_controller(
        &ControllerConfig::Opspace(c.clone()),
        model.clone(),
        reference,
    )
    .unwrap();
    let again: ControllerConfig =
        toml::from_str(&toml::to_string(&ControllerConfig::Opspace(c.clone())).unwrap()).unwrap();
    assert_eq!(again, ControllerConfig::Opspace(c));

    for (src, law) in [
        ("law = \"pd\"\nkp = 1", "pd"),
        ("law = \"pd_gravity\"\nkp = [1, 2]\nkd = 3", "pd_gravity"),
        (
            "law = \"computed_torque\"\nkp = 100\norientation = false\ndamping = 0.1",
            "computed_torque",
        ),
        (
            "law = \"cartesian_pd\"\nkp = 100\nkp_null = 0",
            "cartesian_pd",
        ),
    ] {
        assert_eq!(parse(src).law(), law);
    }
    let ControllerConfig::PdGravity(c) = parse("law = \"pd_gravity\"\nkp = 5") else {
        panic!()
    };
    assert_eq!(c, JointLawConfig::new(vec![5.0]));
    for src in [
        "law = \"pd\"\nkp = 1\nkp_null = 1", // null-space gains are for Cartesian laws
        "law = \"pd\"\nkp = 1\nki = 1",      // unknown key
        "law = \"pid\"\nkp = 1",             // unknown law
        "kp = 1",                            // no law
        "law = \"opspace\"",                 // kp is required
        "law = \"opspace\"\nkp = 1\nposture = 0.5", // posture is a list
        "law = \"opspace\"\nkp = \"high\"",
    ] {
        assert!(toml::from_str::<ControllerConfig>(src).is_err(), "{src}");
    }
}

#[test]
fn opspace_near_a_singularity_damps_and_flags() {
    let model = robot("planar2r");
    let reference =
        Reference::Joint(JointTrajectory::hold(DVector::from_column_slice(&[0.2, 0.5])).unwrap());
    let mut ctrl = build(
        "law = \"opspace\"\nkp = 100\nmanipulability_threshold = 0.01",
        &model,
        reference,
    );
    let mut out = ControlOutput::new(2);
    for q2 in [0.0, 1e-6, 0.01] {
        ctrl.compute(0.0, &[0.2, q2], &[0.1, -0.2], &mut out);
        assert!(out.has(SINGULAR), "q2 = {q2}");
        assert!(!out.has(NONFINITE_GUARD), "q2 = {q2}");
        assert!(out.manipulability < 0.01);
        assert!(
            out.tau.iter().all(|v| v.is_finite() && v.abs() < 100.0),
            "{}",
            out.tau
        );
    }
    ctrl.compute(0.0, &[0.2, 0.5], &[0.0, 0.0], &mut out);
    assert_eq!(out.flags, 0);
    assert!((out.manipulability - 0.25 * 0.5f64.sin()).abs() < 1e-12);
    // at the reference and at rest only gravity remains
    let mut d = Data::new(&model);
    let g = crate::dynamics::gravity(&model, &mut d, &[0.2, 0.5]).clone();
    assert!((&out.tau - g).norm() < 1e-9, "{}", out.tau);
}

#[test]
fn compute_reuses_its_buffers() {
    // Without a counting global allocator (tests/ can install one), check
    // at least that no buffer is replaced across ticks.
    let model = robot("panda");
    let traj = sinusoid(&PANDA_READY, 0.1, 1.0, 0.2);
    let cfg = JointLawConfig::new(vec![100.0]);
    let mut ct = ComputedTorque::new(model.clone(), Reference::Joint(traj.clone()), &cfg).unwrap();
    let mut pd = JointPd::new(model.clone(), Reference::Joint(traj.clone()), &cfg).unwrap();
    let start = ee_pose(&model, &PANDA_READY);
    let circle = CartesianTrajectoryConfig::Circle {
        radius: Some(0.05),
        center_offset: None,
        normal: [0.0, 1.0, 0.0],
        duration: 1.0,
        revolutions: 1.0,
        profile: crate::trajectory::Profile::Cubic,
        start_time: 0.0,
    }
    .build(&start)
    .unwrap();
    let mut os = OpSpace::new(
        model.clone(),
        Reference::Cartesian(circle),
        &TaskLawConfig::new(vec![100.0]),
    )
    .unwrap();
    let mut out = ControlOutput::new(7);
    let out_ptrs = |o: &ControlOutput| [o.tau.as_ptr(), o.q_d.as_ptr(), o.qd_d.as_ptr()];
    let before = (ct.buffers(), pd.buffers(), os.buffers(), out_ptrs(&out));
    let q = PANDA_READY;
    for k in 0..50 {
        let t = k as f64 * 0.01;
        ct.compute(t, &q, &[0.1; 7], &mut out);
        pd.compute(t, &q, &[0.1; 7], &mut out);
        os.compute(t, &q, &[0.1; 7], &mut out);
    }
    assert_eq!(
        before,
        (ct.buffers(), pd.buffers(), os.buffers(), out_ptrs(&out))
    );
}

#[test]
fn model_based_laws_compensate_the_model_friction() {
    // At rest on the set-point every feedback term vanishes: what is left
    // is g(q) plus the friction compensation at the measured q̇.
    let with = {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/robots/panda.toml");
        load_model(&path).unwrap_or_else(|e| panic!("{e}"))
    };
    let without = with.clone().without_friction();
    let q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
    let qd = [0.3, -0.2, 0.1, 0.25, 0.5, -0.4, 0.2];
    let reference =
        || Reference::Joint(JointTrajectory::hold(DVector::from_column_slice(&q)).unwrap());
    let cfg = ControllerConfig::PdGravity(JointLawConfig::new(vec![0.0]));
    let mut a = build_controller(&cfg, with.clone(), reference()).unwrap();
    let mut b = build_controller(&cfg, without, reference()).unwrap();
    let (mut oa, mut ob) = (ControlOutput::new(7), ControlOutput::new(7));
    a.compute(0.0, &q, &qd, &mut oa);
    b.compute(0.0, &q, &qd, &mut ob);
    let shape = crate::sim::PlantFriction::default();
    for (i, &qdi) in qd.iter().enumerate() {
        let f = crate::dynamics::friction::joint_friction(
            &with.joints[i].friction,
            qdi,
            shape.smoothing,
            shape.stribeck_velocity,
        );
        assert!(f.abs() > 0.01);
        assert!((oa.tau[i] - ob.tau[i] - f).abs() < 1e-12, "joint {i}");
    }
}
