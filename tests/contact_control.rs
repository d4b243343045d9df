//! Lockstep closed loops of the force-related control laws against the
//! plant's contact model (`[[environment.plane]]`, `[sensor]`): the shipped
//! contact experiments, plant and controller chained in-process
//! (`PlantCore`/`ControllerCore`, the ticks of a lockstep run over IPC),
//! every tick inspected. The numbers asserted are the experiments' own
//! closed forms and requirements, not the laws' outputs.

mod common;

use nalgebra::{DVector, Vector3};
use torqueloop::config::{ClockMode, Experiment, Overrides};
use torqueloop::dynamics::{self, Data, ReferenceFrame};
use torqueloop::process::{ControllerCore, PlantCore, PlantSetup};

fn experiment(file: &str) -> Experiment {
    let path = common::repo_path(&format!("configs/{file}"));
    let over = Overrides {
        clock: Some(ClockMode::Lockstep),
        ..Default::default()
    };
    Experiment::load(&path, &over).unwrap_or_else(|e| panic!("{e}"))
}

/// One tick as the tests see it: at state k, before the step.
struct Tick<'a> {
    t: f64,
    /// Plant end-effector position (FK of the plant's q).
    x: Vector3<f64>,
    /// The plant's true contact of plane 0.
    contact: &'a torqueloop::sim::ContactState,
    ctrl: &'a ControllerCore,
}

/// Runs `exp` in lockstep; `observe` sees every tick. Returns the final
/// plant and controller.
fn run(exp: &Experiment, mut observe: impl FnMut(&Tick<'_>)) -> (PlantCore, ControllerCore) {
    let mut plant = PlantCore::new(&PlantSetup::of(exp), 0.0);
    let mut ctrl = ControllerCore::of(exp).unwrap_or_else(|e| panic!("{e}"));
    let m = &exp.plant_model;
    let mut fk = Data::new(m);
    for _ in 0..exp.ticks {
        let state = *plant.state();
        let cmd = *ctrl.answer(&state, 0);
        dynamics::forward_kinematics(m, &mut fk, state.q());
        observe(&Tick {
            t: state.t_plant,
            x: fk.o_m_f[m.ee_frame].trans,
            contact: &plant.plant().contacts()[0],
            ctrl: &ctrl,
        });
        plant.tick(Some(&cmd));
    }
    let s = plant.summary();
    assert_eq!(s.missed_commands, 0);
    assert_eq!(s.controller_guard_ticks, 0, "{s:?}");
    assert!(s.final_q.iter().all(|v| v.is_finite()), "{s:?}");
    (plant, ctrl)
}

/// Contact → no-contact transitions of the plant's true contact after `t0`.
#[derive(Default)]
struct Losses {
    was: bool,
    count: u32,
}

impl Losses {
    fn see(&mut self, t: f64, t0: f64, active: bool) {
        if t > t0 && self.was && !active {
            self.count += 1;
        }
        self.was = active;
    }
}

#[test]
fn planar_hybrid_pushes_the_wall_with_10_n_while_sliding() {
    let exp = experiment("planar2r_hybrid_wall.toml");
    let (mut worst, mut n, mut first) = (0.0f64, 0, None);
    let mut losses = Losses::default();
    let mut y_err = 0.0f64;
    run(&exp, |k| {
        if k.contact.active && first.is_none() {
            first = Some(k.t);
        }
        losses.see(k.t, 1.5, k.contact.active);
        let o = k.ctrl.output();
        assert!(o.has_force);
        if k.t >= 2.5 {
            // settled: the line ended at 2 s
            worst = worst.max((k.contact.normal_force - 10.0).abs() / 10.0);
            n += 1;
            let (xd, _) = o.x_d().unwrap();
            y_err = y_err.max((k.x.y - xd.y).abs());
            assert!(o.in_contact);
        }
    });
    let first = first.expect("the tool reaches the wall");
    eprintln!(
        "planar hybrid: first contact {first} s, steady force error {:.4} %, y error {y_err:.2e} m",
        100.0 * worst
    );
    assert!(
        (0.6..1.0).contains(&first),
        "first contact at {first} s (4 cm at 5 cm/s)"
    );
    assert!(n > 900);
    assert!(
        worst < 0.01,
        "steady-state force error {:.3} %",
        100.0 * worst
    );
    assert_eq!(losses.count, 0, "contact lost after settling");
    assert!(y_err < 1e-3, "tangential error {y_err} m");
}

#[test]
fn panda_wiping_presses_10_n_and_keeps_the_circle_in_the_table_plane() {
    let exp = experiment("panda_wiping.toml");
    let mut first = None;
    let mut losses = Losses::default();
    let (mut sq, mut n, mut max_err) = (0.0, 0u32, 0.0f64);
    let (mut f_sum, mut f_n, mut f_end) = (0.0, 0u32, 0.0);
    run(&exp, |k| {
        if k.contact.active && first.is_none() {
            first = Some(k.t);
        }
        losses.see(k.t, 1.0, k.contact.active);
        // pressing: in contact, the force ramp (0.3 s) done
        if first.is_some_and(|t0| k.t > t0 + 0.5) {
            let (xd, _) = k.ctrl.output().x_d().unwrap();
            let e = ((k.x.x - xd.x).powi(2) + (k.x.y - xd.y).powi(2)).sqrt();
            sq += e * e;
            n += 1;
            max_err = max_err.max(e);
            f_sum += k.contact.normal_force;
            f_n += 1;
            f_end = k.contact.normal_force;
        }
    });
    let first = first.expect("the tool reaches the table");
    assert!(first < 0.4, "first contact at {first} s (1 cm at 5 cm/s)");
    assert!(n > 4000, "{n} pressing ticks");
    let rms = (sq / n as f64).sqrt();
    let mean = f_sum / f_n as f64;
    eprintln!(
        "wiping: first contact {first} s, in-plane RMS {rms:.2e} m (max {max_err:.2e} m), \
         mean F_n {mean:.4} N, final F_n {f_end:.4} N"
    );
    assert!(rms < 1e-3, "in-plane RMS error {rms} m (max {max_err} m)");
    assert_eq!(losses.count, 0, "contact lost while wiping");
    assert!((mean - 10.0).abs() < 0.2, "mean normal force {mean} N");
    // the circle ends at rest at 4 s: static friction, the force settles
    assert!((f_end - 10.0).abs() < 0.1, "final normal force {f_end} N");
}

#[test]
fn impedance_settles_behind_the_wall_at_the_series_spring_force_and_the_observer_sees_it() {
    let exp = experiment("panda_impedance_wall.toml");
    let (kc, kw, d) = (1000.0, 5000.0, 0.02);
    let mut peak = 0.0f64;
    let (plant, ctrl) = run(&exp, |k| peak = peak.max(k.contact.normal_force));
    let c = plant.plant().contacts()[0];
    let want = kc * kw / (kc + kw) * d;
    eprintln!(
        "impedance: F_n {} N (closed form {want} N), penetration {} m, peak {peak} N",
        c.normal_force, c.penetration
    );
    assert!(
        ((c.normal_force - want) / want).abs() < 0.01,
        "normal force {} N, closed form {want} N",
        c.normal_force
    );
    assert!(
        ((c.penetration - kc / (kc + kw) * d) / (kc / (kc + kw) * d)).abs() < 0.01,
        "penetration {} m",
        c.penetration
    );
    assert!(
        c.force.y.abs() + c.force.z.abs() < 1e-9,
        "frictionless: {}",
        c.force
    );
    assert!(peak >= want, "impact peak {peak} N");
    // The observer converges to the true external torque Jᵀ F of the
    // resting contact.
    let m = &exp.plant_model;
    let mut d = Data::new(m);
    let q = plant.plant().q.as_slice();
    dynamics::frame_jacobian(m, &mut d, q, m.ee_frame, ReferenceFrame::LocalWorldAligned);
    let truth = DVector::from_fn(m.dof(), |j, _| {
        (0..3).map(|r| d.jacobian[(r, j)] * c.force[r]).sum::<f64>()
    });
    let est = ctrl.tau_ext_estimate().expect("[observer]");
    let err = (DVector::from_column_slice(est) - &truth).amax();
    eprintln!(
        "observer: max |r − Jᵀ F| = {err:.3e} N·m, max |Jᵀ F| = {:.3} N·m",
        truth.amax()
    );
    assert!(
        err < 0.01 * truth.amax(),
        "observer {est:?} vs Jᵀ F = {truth}"
    );
}

/// What a recorded run's log says at each state (by seq).
#[derive(Default)]
struct Logged {
    topics: std::collections::HashMap<u16, String>,
    q: std::collections::BTreeMap<u64, Vec<f64>>,
    /// Per plane the force on the robot (world).
    force: std::collections::BTreeMap<u64, Vec<Vector3<f64>>>,
    tau_ext: std::collections::BTreeMap<u64, Vec<f64>>,
    /// By the seq of the state it answers.
    estimate: std::collections::BTreeMap<u64, Vec<f64>>,
}

impl torqueloop::log::reader::LogVisitor for Logged {
    fn channel(&mut self, c: &torqueloop::log::reader::ChannelInfo) {
        self.topics.insert(c.id, c.topic.clone());
    }

    fn message(&mut self, m: &torqueloop::log::reader::MessageRef<'_>) {
        use torqueloop::log::reader::{JointStateBuf, decode_contact, decode_joint_state};
        let seq = m.sequence as u64;
        let mut js = JointStateBuf::default();
        let effort = |js: &mut JointStateBuf| {
            decode_joint_state(m.data, js, false).expect("a joint state");
            js.effort.clone()
        };
        match self.topics[&m.channel_id].as_str() {
            "/joint_states" => {
                decode_joint_state(m.data, &mut js, false).expect("a joint state");
                self.q.insert(seq, js.position.clone());
            }
            "/contact" => {
                let c = decode_contact(m.data).expect("a contact message");
                let f = c.force[..c.count as usize]
                    .iter()
                    .map(|v| Vector3::new(v.x, v.y, v.z))
                    .collect();
                self.force.insert(seq, f);
            }
            "/plant/tau_ext" => {
                self.tau_ext.insert(seq, effort(&mut js));
            }
            "/controller/tau_ext_estimate" => {
                self.estimate.insert(seq, effort(&mut js));
            }
            _ => {}
        }
    }
}

/// The log of a recorded contact run carries the plant's true external
/// torque: `/plant/tau_ext` is `Σ_c J_cᵀ F_c` of the logged `/contact`
/// forces at the logged `q` (the library's frame Jacobian, moved to the
/// contact point), and the momentum observer's logged estimate converges
/// to it in the resting contact as its first-order dynamics
/// `ṙ = K_O (τ_ext − r)` (De Luca & Mattone 2005, eq. (9)) allow:
/// `|r_i(t) − τ_i(t)| ≤ e^{−K_O (t − t₀)} |r_i(t₀) − τ_i(t₀)| + max |τ̇_i| / K_O`
/// on `[t₀, t]`. `analyze` reports the same error.
#[test]
fn the_logged_true_tau_ext_is_jt_f_and_the_observer_converges_to_it() {
    use torqueloop::analysis::{AnalyzeOptions, analyze_file, report};
    use torqueloop::process::recorder::record_lockstep_in_process;

    let exp = experiment("panda_impedance_wall.toml");
    let dir = std::env::temp_dir().join(format!("torqueloop-tau-ext-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("impedance.mcap");
    record_lockstep_in_process(&exp, &path, 0.0).unwrap_or_else(|e| panic!("{e}"));
    let mut logged = Logged::default();
    torqueloop::log::reader::read_file(&path, &mut logged, &Default::default()).unwrap();
    let m = &exp.plant_model;
    let n = m.dof();
    assert_eq!(logged.tau_ext.len() as u64, exp.ticks + 1, "one per state");

    // 1. τ_ext = Σ_c J_cᵀ F_c, J_c = J_v − [c − o]× J_ω of the frame origin o
    let mut d = Data::new(m);
    let (mut in_contact, mut worst, mut largest) = (0, 0.0f64, 0.0f64);
    for (seq, tau) in &logged.tau_ext {
        let q = &logged.q[seq];
        let forces = &logged.force[seq];
        let mut want = DVector::<f64>::zeros(n);
        for (p, f) in exp.environment.planes.iter().zip(forces) {
            if f.norm() == 0.0 {
                continue;
            }
            dynamics::frame_jacobian(m, &mut d, q, p.frame, ReferenceFrame::LocalWorldAligned);
            let r = -p.normal * p.radius; // c − o
            for j in 0..n {
                let jv = Vector3::new(d.jacobian[(0, j)], d.jacobian[(1, j)], d.jacobian[(2, j)]);
                let jw = Vector3::new(d.jacobian[(3, j)], d.jacobian[(4, j)], d.jacobian[(5, j)]);
                want[j] += (jv - r.cross(&jw)).dot(f);
            }
        }
        if want.amax() > 0.0 {
            in_contact += 1;
        }
        let err = (DVector::from_column_slice(tau) - &want).amax();
        worst = worst.max(err);
        largest = largest.max(want.amax());
    }
    eprintln!(
        "/plant/tau_ext vs Jᵀ F: max error {worst:.3e} N·m over {} states \
         ({in_contact} in contact, max |Jᵀ F| {largest:.3} N·m)",
        logged.tau_ext.len()
    );
    assert!(in_contact > 1000, "{in_contact} states in contact");
    assert!(
        worst <= 1e-12 * largest.max(1.0),
        "max |τ_ext − Jᵀ F| = {worst:e}"
    );

    // 2. the observer in the resting contact, from t₀ = 1.2 s (the target
    // stopped at 1 s; the robot settles). The error e = r − τ_ext of the
    // discrete observer (`control::observer`, a = K_O Δ) obeys
    // e_k = (1 − a) e_{k−1} − (1 − a) Δτ_k + a (τ̄_k − τ_k) + ε_k, so
    // |e_k| ≤ b_k with b_k = e^{−a} b_{k−1} + |Δτ_k| (the sampled
    // e^{−K_O (t − t₀)} |e(t₀)| + ∫ e^{−K_O (t − s)} |τ̇| ds), plus what the
    // observer cannot tell from τ_ext (ε: the plant's friction regularised
    // near q̇ = 0 and RK4 against the observer's trapezoidal quadrature),
    // allowed as 1e-5 of the largest |τ_ext| (measured: ≤ 5e-6 N·m).
    let k_o = 50.0; // [observer] gain of the experiment
    assert_eq!(
        exp.observer.as_ref().map(|g| g.as_slice().to_vec()),
        Some(vec![k_o; n]),
        "the experiment's observer gain"
    );
    let a = k_o * exp.period();
    let floor = 1e-5 * largest;
    let t0 = 1.2;
    let k0 = (t0 / exp.period()).round() as u64;
    let err_of = |k: u64, i: usize| (logged.estimate[&k][i] - logged.tau_ext[&k][i]).abs();
    let mut b: Vec<f64> = (0..n).map(|i| err_of(k0, i)).collect();
    let e0 = b.clone();
    let (mut checked, mut tail, mut sq, mut max_norm) = (0u64, 0.0f64, 0.0f64, 0.0f64);
    for k in k0 + 1..=exp.ticks {
        let (Some(est), Some(truth)) = (logged.estimate.get(&k), logged.tau_ext.get(&k)) else {
            panic!("state {k} has no estimate or no truth");
        };
        let prev = &logged.tau_ext[&(k - 1)];
        for i in 0..n {
            b[i] = (-a).exp() * b[i] + (truth[i] - prev[i]).abs();
            let err = (est[i] - truth[i]).abs();
            assert!(
                err <= b[i] + floor,
                "t = {} s joint {i}: |r − τ_ext| = {err:e} > {:e} + {floor:e}",
                k as f64 * exp.period(),
                b[i]
            );
            if k as f64 * exp.period() >= 2.0 {
                tail = tail.max(err);
            }
        }
        let e2: f64 = (0..n).map(|i| (est[i] - truth[i]).powi(2)).sum();
        if k as f64 * exp.period() >= 2.0 {
            sq += e2;
            max_norm = max_norm.max(e2.sqrt());
            checked += 1;
        }
    }
    eprintln!(
        "observer from t₀ = {t0} s: initial error {e0:?} N·m, \
         largest error after 2 s {tail:e} N·m, envelope at the end {b:?}"
    );
    assert!(checked > 900);
    // converged: after 2 s within 1e-5 of the contact torque
    assert!(tail <= floor, "{tail:e} N·m");

    // 3. analyze reports the same error (‖r − τ_ext‖ per state, from 2 s)
    let opts = AnalyzeOptions {
        from_s: Some(2.0),
        ..Default::default()
    };
    let a = analyze_file(&path, &opts, &mut |_, _| {}).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    let c = a.contact.as_ref().expect("contact figures");
    eprintln!(
        "analyze from 2 s: τ_ext estimate RMS {:?} max {:?} N·m ({} ticks)",
        c.tau_ext_estimate_rms_error_nm,
        c.tau_ext_estimate_max_error_nm,
        c.tau_ext_estimate_samples
    );
    assert_eq!(c.tau_ext_estimate_samples, checked);
    let rms = (sq / checked as f64).sqrt();
    let got_rms = c.tau_ext_estimate_rms_error_nm.expect("observer error");
    assert!(
        (got_rms - rms).abs() <= 1e-12 * rms.max(1e-300),
        "{got_rms} vs {rms}"
    );
    assert_eq!(c.tau_ext_estimate_max_error_nm, Some(max_norm));
    assert!(report::json(&a)["tau_ext_estimate_rms_error_nm"].is_number());
}

/// Admittance control (`control::admittance`) at rest against the wall:
/// the closed form of the outer loop's statics with an exact inner motion
/// loop, `f_e = K_w (K_a d + f_d) / (K_a + K_w)` (Siciliano et al. §9.3),
/// within 1 %: 20.83 N for the shipped experiment (`K_a` = 1000 N/m, the
/// target 2 cm behind the wall, `f_d` = 5 N), and `f_e = f_d` = 10 N for
/// `K_a = 0` (force control by the integrating admittance); frictionless:
/// no tangential force.
#[test]
fn admittance_settles_at_the_closed_form_force() {
    let path = common::repo_path("configs/panda_admittance_wall.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let over = Overrides {
        clock: Some(ClockMode::Lockstep),
        ..Default::default()
    };
    let kw = 5000.0;
    let d = 0.02;
    for (ka, fd) in [(1000.0, 5.0), (0.0, 10.0)] {
        let t = text
            .replace(
                "admittance_stiffness = 1000.0",
                &format!("admittance_stiffness = {ka:?}"),
            )
            .replace(
                "force = [5.0, 0.0, 0.0]",
                &format!("force = [{fd:?}, 0.0, 0.0]"),
            );
        let exp = Experiment::from_str(&t, &path, &over).unwrap_or_else(|e| panic!("{e}"));
        let mut peak = 0.0f64;
        let (plant, _) = run(&exp, |k| peak = peak.max(k.contact.normal_force));
        let c = plant.plant().contacts()[0];
        let want = kw * (ka * d + fd) / (ka + kw);
        eprintln!(
            "admittance K_a = {ka}, f_d = {fd}: F_n {} N (closed form {want} N), \
             penetration {} m, peak {peak} N",
            c.normal_force, c.penetration
        );
        assert!(
            ((c.normal_force - want) / want).abs() < 0.01,
            "K_a = {ka}: normal force {} N, closed form {want} N",
            c.normal_force
        );
        assert!(
            ((c.penetration - want / kw) / (want / kw)).abs() < 0.01,
            "penetration {} m",
            c.penetration
        );
        assert!(
            c.force.y.abs() + c.force.z.abs() < 1e-9,
            "frictionless: {}",
            c.force
        );
    }
}
